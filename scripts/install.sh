#!/usr/bin/env bash
# Set up LIOM on ROS 2 in a project-local virtualenv: pinned ROS 2 Jazzy wheels and the rest of
# requirements.lock, the repairs those wheels need, liom_msgs built into the venv prefix, and the
# three Python packages installed in editable mode.
#
# Idempotent: each step records a hash of its inputs and is skipped while they are unchanged, so a
# second run with nothing changed only checks. Loud: a failing step is named, with its log.
#
# Environment: LIOM_VENV (default <repo>/.venv), LIOM_PYTHON (default python3.11).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
venv=${LIOM_VENV:-$root/.venv}
python=${LIOM_PYTHON:-python3.11}
state=$venv/.liom-install
python_packages=(liom_env_node liom_agent_node liom_trainer)

say() { printf 'install: %s\n' "$*"; }
fail() { printf 'install: FAILED: %s\n' "$*" >&2; exit 1; }

# run_step NAME INPUTS_HASH COMMAND...: run COMMAND unless NAME last succeeded with INPUTS_HASH.
run_step() {
    local name=$1 hash=$2
    shift 2
    if [[ -f $state/$name.hash && $(<"$state/$name.hash") == "$hash" ]]; then
        say "$name: up to date"
        return 0
    fi
    say "$name: running (log: $state/logs/$name.log)"
    mkdir -p "$state/logs"
    rm -f "$state/$name.hash"
    if ! "$@" >"$state/logs/$name.log" 2>&1; then
        printf 'install: FAILED at step %s; last lines of %s:\n' "$name" "$state/logs/$name.log" >&2
        tail -n 30 "$state/logs/$name.log" >&2
        exit 1
    fi
    printf '%s\n' "$hash" >"$state/$name.hash"
    say "$name: done"
}

hash_files() { (cd "$root" && sha256sum "$@" | sha256sum | cut -d' ' -f1); }

# --- interpreter -----------------------------------------------------------------------------
command -v "$python" >/dev/null 2>&1 || fail "no $python on PATH; set LIOM_PYTHON to a CPython 3.11 interpreter"
"$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' \
    || fail "$python is not CPython 3.11 (the torch 2.13.0 CPU build and the ROS wheels used here need 3.11)"
"$python" -c 'import sysconfig, os, sys; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
    || fail "$python has no development headers (Python.h); install them (Debian: python3.11-dev)"
command -v cmake >/dev/null 2>&1 || fail "cmake is not installed (Debian: apt-get install cmake)"
command -v c++ >/dev/null 2>&1 || fail "no C++ compiler (Debian: apt-get install g++)"

# --- virtualenv --------------------------------------------------------------------------------
if [[ ! -x $venv/bin/python ]]; then
    say "venv: creating $venv"
    "$python" -m venv "$venv" || fail "step venv: could not create $venv"
else
    say "venv: up to date"
fi
mkdir -p "$state"
vpy=$venv/bin/python

# --- pinned packages ---------------------------------------------------------------------------
pip_version=$(sed -n 's/^pip==//p' "$root/requirements.lock")
install_packages() {
    "$vpy" -m pip install --disable-pip-version-check "pip==$pip_version"
    "$vpy" -m pip install --disable-pip-version-check -r "$root/requirements.lock"
    # Nothing unpinned may have slipped in: every installed distribution must be in the lock.
    "$vpy" -m pip inspect 2>/dev/null | "$vpy" -c '
import json, sys
locked = {l.split("==")[0].lower().replace("_", "-") for l in open(sys.argv[1]) if "==" in l}
extra = [d["metadata"]["name"] for d in json.load(sys.stdin)["installed"]
         if d.get("installer") == "pip" and d["metadata"]["name"].lower().replace("_", "-") not in locked
         and not d["metadata"]["name"].startswith("liom")]
sys.exit(f"installed but not locked: {extra}" if extra else 0)
' "$root/requirements.lock"
}
run_step packages "$(hash_files requirements.lock)" install_packages

# --- repair the ROS wheels' CMake exports ------------------------------------------------------
# The wheels were built in a manylinux container; their exported targets name its Python and NumPy
# include directories, which makes CMake refuse to configure anything that links against them.
repair_exports() {
    local include numpy_include files
    include=$("$vpy" -c 'import sysconfig; print(sysconfig.get_paths()["include"])')
    numpy_include=$("$vpy" -c 'import numpy; print(numpy.get_include())')
    mapfile -t files < <(grep -l '/opt/python/cp311-cp311' "$venv"/share/*/cmake/*.cmake || true)
    echo "patching ${#files[@]} files: include=$include numpy=$numpy_include"
    ((${#files[@]} == 0)) || sed -i \
        -e "s#/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include#$numpy_include#g" \
        -e "s#/opt/python/cp311-cp311/include/python3.11#$include#g" "${files[@]}"
    ! grep -q '/opt/python/cp311-cp311' "$venv"/share/*/cmake/*.cmake
}
run_step repair-wheels "$(hash_files requirements.lock scripts/install.sh)" repair_exports

# --- liom_msgs into the venv prefix ------------------------------------------------------------
# Installing into the venv prefix puts the typesupport libraries next to the ROS wheels' own, in
# <venv>/lib, which the wheels' start-up hook already adds to LD_LIBRARY_PATH.
build_messages() {
    export AMENT_PREFIX_PATH=$venv CMAKE_PREFIX_PATH=$venv
    rm -rf "$root/build/liom_msgs"
    cmake -S "$root/src/liom_msgs" -B "$root/build/liom_msgs" \
        -DCMAKE_INSTALL_PREFIX="$venv" -DPython3_EXECUTABLE="$vpy" -DBUILD_TESTING=OFF
    cmake --build "$root/build/liom_msgs" -j "$(nproc)"
    cmake --install "$root/build/liom_msgs"
    "$vpy" -c 'import liom_msgs.msg, liom_msgs_py; print("liom_msgs imports")'
}
mapfile -t msg_inputs < <(cd "$root" && find src/liom_msgs -type f -not -name '*.pyc' | sort)
run_step liom_msgs "$(hash_files requirements.lock scripts/install.sh "${msg_inputs[@]}")" build_messages

# --- the Python packages, editable ----------------------------------------------------------------
install_python_packages() {
    local args=()
    for pkg in "${python_packages[@]}"; do args+=(-e "$root/src/$pkg"); done
    "$vpy" -m pip install --disable-pip-version-check --no-deps --no-build-isolation "${args[@]}"
    # Editable installs skip setup.py's data_files; register the packages in the venv's ament
    # index as colcon would, so ament_index_python finds their share directories here too.
    for pkg in "${python_packages[@]}"; do
        install -D -m 644 "$root/src/$pkg/resource/$pkg" "$venv/share/ament_index/resource_index/packages/$pkg"
        install -D -m 644 "$root/src/$pkg/package.xml" "$venv/share/$pkg/package.xml"
    done
}
mapfile -t py_inputs < <(cd "$root" && for p in "${python_packages[@]}"; do
    ls "src/$p/setup.py" "src/$p/setup.cfg" "src/$p/package.xml" "src/$p/resource/$p"; done)
run_step python-packages "$(hash_files requirements.lock scripts/install.sh "${py_inputs[@]}")" install_python_packages

say "ready: $venv"

"""``liom-run <package> <executable> [args]``: the pip-install stand-in for ``ros2 run``.

On a full ROS 2 install ``ros2 run`` finds ``lib/<package>/<executable>`` through the ament index.
The PyPI wheels ship no ``ros2`` command, so this looks the same executable up among the
package's declared console scripts and runs it in this interpreter with the remaining arguments.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib.metadata import EntryPoint, entry_points

__all__ = ['executables', 'main']


def _normalise(name: str) -> str:
    return name.lower().replace('-', '_')


def executables(package: str) -> dict[str, EntryPoint]:
    """Return the console scripts that ``package`` declares, by name."""
    return {
        ep.name: ep
        for ep in entry_points(group='console_scripts')
        if ep.dist is not None and _normalise(ep.dist.name) == _normalise(package)
    }


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``argv[1]`` of package ``argv[0]`` with the rest of ``argv`` as its arguments."""
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) < 2 or args[0] in ('-h', '--help'):
        print('usage: liom-run <package> <executable> [arguments, e.g. --ros-args -p name:=value]')
        return 0 if args[:1] in (['-h'], ['--help']) else 2
    package, executable, rest = args[0], args[1], args[2:]
    found = executables(package)
    if not found:
        print(f"liom-run: package '{package}' is not installed or declares no executables", file=sys.stderr)
        return 2
    if executable not in found:
        print(
            f"liom-run: no executable '{executable}' in package '{package}'; "
            f'it has: {", ".join(sorted(found))}',
            file=sys.stderr,
        )
        return 2
    sys.argv = [executable, *rest]
    result = found[executable].load()()
    return result if isinstance(result, int) else 0


if __name__ == '__main__':
    sys.exit(main())

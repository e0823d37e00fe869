"""Build script of the liom_env_node ament_python package (colcon build, or pip install)."""

from pathlib import Path

from setuptools import find_packages, setup

package_name = 'liom_env_node'
CONFIG_SUFFIXES = ('.yaml', '.rviz', '.json')
# Parameter files, and the RViz config and Foxglove layout of the views.
config_files = [str(p) for p in sorted(Path('liom_env_node/config').glob('*')) if p.suffix in CONFIG_SUFFIXES]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    package_data={package_name: ['weights/*.npz', *(f'config/*{suffix}' for suffix in CONFIG_SUFFIXES)]},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', config_files),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='LIOM on ROS 2 maintainers',
    maintainer_email='maintainers@liom.invalid',
    description='Environments and opponent policies of LIOM on ROS 2, and the node that hosts them.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'env_node = liom_env_node.env_node:main',
            'liom-env-benchmark = liom_env_node.benchmark:main',
        ],
    },
)

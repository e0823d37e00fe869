"""Build script of the liom_agent_node ament_python package (colcon build, or pip install)."""

from setuptools import find_packages, setup

package_name = 'liom_agent_node'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='LIOM on ROS 2 maintainers',
    maintainer_email='maintainers@liom.invalid',
    description='Execution-time opponent model (encoder) and policy of LIOM on ROS 2, and the agent node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'agent_node = liom_agent_node.agent_node:main',
        ],
    },
)

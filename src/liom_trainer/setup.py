"""Build script of the liom_trainer ament_python package (colcon build, or pip install)."""

from setuptools import find_packages, setup

package_name = 'liom_trainer'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # The Fast DDS profile for lossy links (README, "Arenas on other machines").
    package_data={package_name: ['config/*.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['liom_trainer/config/fastdds_lossy_links.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='LIOM on ROS 2 maintainers',
    maintainer_email='maintainers@liom.invalid',
    description='Training side of LIOM on ROS 2: decoder, losses, learners, trainer node, recorder, CLI.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'trainer_node = liom_trainer.trainer_node:main',
            'recorder_node = liom_trainer.recorder_node:main',
            'liom-run = liom_trainer.run:main',
            'liom = liom_trainer.cli:main',
        ],
    },
)

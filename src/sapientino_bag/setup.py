from setuptools import find_packages, setup

package_name = 'sapientino_bag'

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
    maintainer='Sapientino team',
    maintainer_email='sapientino@example.com',
    description='rosbag2-compatible MCAP recorder, player and bag inspection tools.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'recorder_node = sapientino_bag.recorder_node:main',
            'replay = sapientino_bag.replay:main',
            'bag = sapientino_bag.bag_cli:main',
        ],
    },
)

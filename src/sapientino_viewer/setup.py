from setuptools import find_packages, setup

package_name = 'sapientino_viewer'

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
    description='Live Foxglove WebSocket viewer of the ROS graph (topics and derived channels).',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'viewer_node = sapientino_viewer.viewer_node:main',
            'recorder_viewer_node = sapientino_viewer.recorder_viewer_node:main',
            'snapshot = sapientino_viewer.snapshot:main',
        ],
    },
)

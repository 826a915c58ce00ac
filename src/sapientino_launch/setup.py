from setuptools import find_packages, setup

package_name = 'sapientino_launch'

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
    description='Process launcher for the Sapientino graph (what ros2 launch would do) and the train entry point used by run.sh.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'train = sapientino_launch.train:main',
        ],
    },
)

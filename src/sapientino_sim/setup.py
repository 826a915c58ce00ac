from glob import glob

from setuptools import find_packages, setup

package_name = 'sapientino_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        # the seed maps as files: templates for one's own maps (map:=/path/to/file.txt)
        ('share/' + package_name + '/maps', sorted(glob('maps/*.txt'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='Sapientino team',
    maintainer_email='sapientino@example.com',
    description='Sapientino grid simulator: the simulated robot (maps and dynamics from sapientino_contract), gymnasium env, planner and the sim_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = sapientino_sim.sim_node:main',
            'generate_map = sapientino_sim.map_generator:main',
        ],
    },
)

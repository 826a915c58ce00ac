from setuptools import find_packages, setup

package_name = 'automaton_monitor'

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
    description='Task DFA from LDLf/LTLf formulas (flloat), shaped reward, counterfactual table and the monitor_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'monitor_node = automaton_monitor.monitor_node:main',
        ],
    },
)

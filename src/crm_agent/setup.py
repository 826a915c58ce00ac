from setuptools import find_packages, setup

package_name = 'crm_agent'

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
    description='Gated-expert DQN with Counterfactual Experiences for Reward Machines (CRM): core and agent_node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'agent_node = crm_agent.agent_node:main',
        ],
    },
)

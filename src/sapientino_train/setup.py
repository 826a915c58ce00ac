from setuptools import find_packages, setup

package_name = 'sapientino_train'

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
    description='Headless and offline trainers and the greedy evaluation protocol.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'train_headless = sapientino_train.headless_trainer:main',
            'train_offline = sapientino_train.offline_trainer:main',
        ],
    },
)

from setuptools import find_packages, setup

package_name = 'central_ivhm'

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
    maintainer='IVHM maintainers',
    maintainer_email='ivhm@example.org',
    description='Central IVHM: receding-horizon GLS fault estimation, uncertainty and parametric alerts',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'central_node=central_ivhm.central_node:main',
        ],
    },
)

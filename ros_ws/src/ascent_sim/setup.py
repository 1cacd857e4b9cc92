from setuptools import find_packages, setup

package_name = 'ascent_sim'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', ['config/fastdds_profile.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='IVHM maintainers',
    maintainer_email='ivhm@example.org',
    description='Planar two-stage ascent simulator, vehicle physics and bus contract (shared), MCAP recording and replay',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node=ascent_sim.sim_node:main',
            'player_node=ascent_sim.player_node:main',
            'recorder_node=ascent_sim.recorder_node:main',
        ],
    },
)

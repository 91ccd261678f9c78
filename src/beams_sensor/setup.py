from setuptools import find_packages, setup

package_name = 'beams_sensor'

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
    maintainer='BeAMS / IR-LPS localization team',
    maintainer_email='robotics@example.org',
    description='BeAMS rotating turret physics, the edge decoder, the turret sensor node and the Table II reproduction.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'turret_sensor_node = beams_sensor.sensor_node:main',
            'turret_simulator = beams_sensor.simulator_node:main',
            'beams-table2 = beams_sensor.table2:main',
        ],
    },
)

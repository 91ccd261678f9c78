from glob import glob

from setuptools import find_packages, setup

package_name = 'beams_sensor'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    # config/: this package's parameter / data files, read through importlib.resources
    # (interfaces_py.package_files); also installed as ament share data below.
    package_data={package_name: ['config/*']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', sorted(glob(package_name + '/config/*'))),
    ],
    install_requires=['setuptools'],
    zip_safe=False,                    # config files are handed to node processes by path
    maintainer='BeAMS / IR-LPS localization team',
    maintainer_email='robotics@example.org',
    description='BeAMS rotating turret physics, the edge decoder, the turret sensor node and the Table II reproduction.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'turret_sensor_node = beams_sensor.executables:turret_sensor_node',
            'turret_simulator = beams_sensor.executables:turret_simulator',
            'beams-table2 = beams_sensor.table2:main',
        ],
    },
)

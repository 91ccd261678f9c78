from setuptools import find_packages, setup

package_name = 'beams_beacons'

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
    description='BeAMS On-Off-Keying code families, their validation, and the beacon node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'beacon_node = beams_beacons.beacon_node:main',
        ],
    },
)

from setuptools import find_packages, setup

package_name = 'irlps_receivers'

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
    description='IR-LPS hardware/noise model, DPOA estimator, coverage maps and the ceiling receivers node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'receivers_node = irlps_receivers.receivers_node:main',
            'irlps-precision = irlps_receivers.precision_cli:main',
            'irlps-coverage = irlps_receivers.coverage_cli:main',
        ],
    },
)

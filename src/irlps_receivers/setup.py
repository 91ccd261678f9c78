from glob import glob

from setuptools import find_packages, setup

package_name = 'irlps_receivers'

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
    description='IR-LPS hardware/noise model, DPOA estimator, coverage maps and the ceiling receivers node.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'receivers_node = irlps_receivers.executables:receivers_node',
            'irlps-precision = irlps_receivers.precision_cli:main',
            'irlps-coverage = irlps_receivers.coverage_cli:main',
        ],
    },
)

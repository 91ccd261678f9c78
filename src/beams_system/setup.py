from glob import glob

from setuptools import find_packages, setup

package_name = 'beams_system'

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
    description='Orchestrator (beams-system, in place of ROS launch), topic inspection CLI (beams-topic), random sites (beams-site), offline pipeline (beams-sim), accuracy maps and placement (beams-plan), input fuzzer (beams-fuzz), recording and replay (beams-bag), run report and plot.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'beams-system = beams_system.cli:main',
            'beams-topic = beams_system.topic_cli:main',
            'beams-site = beams_system.sites:main',
            'beams-sim = beams_system.sim_cli:main',
            'beams-fuzz = beams_system.fuzz:main',
            'beams-bag = beams_system.bag_cli:main',
            'beams-plan = beams_system.planner:main',
        ],
    },
)

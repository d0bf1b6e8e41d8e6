from setuptools import setup

package_name = 'ewb_runtime'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    package_data={package_name: ['py.typed', 'fastdds_profile.xml',
                                 'fastdds_localhost_profile.xml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    # Runtime dependencies are declared in package.xml (ROS) and requirements.txt (venv); listing
    # them here would make `setup.py develop` under colcon try to fetch them.
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='EWB corner module team',
    maintainer_email='ewb-corner-module@example.com',
    description=('EWB node plumbing: node parts (status reporter, parameter binding, pacer), '
                 'take loop, the fault schedule, process and realtime handling'),
    license='Apache-2.0',
)

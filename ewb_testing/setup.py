from setuptools import setup

package_name = 'ewb_testing'

setup(
    name=package_name,
    version='0.3.0',
    packages=[package_name],
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='EWB corner module team',
    maintainer_email='ewb-corner-module@example.com',
    description=('pytest plugin: EWB runs in lockstep or realtime on a private DDS domain, the '
                 'same scenario offline, a topic probe, fault injection, figures'),
    license='Apache-2.0',
    entry_points={'pytest11': ['ewb_testing = ewb_testing.plugin']},
)

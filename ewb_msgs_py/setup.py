from setuptools import setup

package_name = 'ewb_msgs_py'

setup(
    name=package_name,
    version='0.1.0',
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
    description='EWB interface contract: topics, QoS, conversions',
    license='Apache-2.0',
)

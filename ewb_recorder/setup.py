from setuptools import setup

package_name = 'ewb_recorder'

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
    description='EWB recorder (rosbag2-layout MCAP) and bag tools',
    license='Apache-2.0',
    # `ewb-recorder`/`ewb-bag` for a venv, `recorder`/`bag` for `ros2 run ewb_recorder ...`.
    entry_points={'console_scripts': [
        'ewb-recorder = ewb_recorder.recorder_node:main',
        'recorder = ewb_recorder.recorder_node:main',
        'ewb-bag = ewb_recorder.cli:main',
        'bag = ewb_recorder.cli:main',
    ]},
)

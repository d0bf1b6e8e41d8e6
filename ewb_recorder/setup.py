from setuptools import setup

package_name = 'ewb_recorder'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    package_data={package_name: ['py.typed']},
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
    description=('EWB recorder (rosbag2-layout MCAP, continuous or snapshots), live view '
                 '(Foxglove WebSocket) and bag tools'),
    license='Apache-2.0',
    # Each twice: `ewb-X` for a venv's bin/, `X` for `ros2 run ewb_recorder X`.
    entry_points={'console_scripts': [
        'ewb-recorder = ewb_recorder.entry:recorder',
        'recorder = ewb_recorder.entry:recorder',
        'ewb-bag = ewb_recorder.cli:main',
        'bag = ewb_recorder.cli:main',
        'ewb-live = ewb_recorder.entry:live',
        'live = ewb_recorder.entry:live',
    ]},
)

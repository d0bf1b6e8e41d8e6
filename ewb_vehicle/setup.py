from setuptools import setup

package_name = 'ewb_vehicle'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    package_data={package_name: ['py.typed', 'config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', [package_name + '/config/midsize_car.yaml']),
    ],
    # Runtime dependencies are declared in package.xml (ROS) and requirements.txt (venv); listing
    # them here would make `setup.py develop` under colcon try to fetch them.
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='EWB corner module team',
    maintainer_email='ewb-corner-module@example.com',
    description=('Vehicle around four EWB corners: chassis, wheels, tyres, wheel-speed '
                 'sensors, brake distribution and ABS, straight-line stop metrics; the vehicle '
                 'node (the car and its four corner plants) and the ABS node'),
    license='Apache-2.0',
    # Each twice: `ewb-X` for a venv's bin/, `X` for `ros2 run ewb_vehicle X`.
    entry_points={'console_scripts': [
        'ewb-vehicle = ewb_vehicle.entry:vehicle',
        'vehicle = ewb_vehicle.entry:vehicle',
        'ewb-abs = ewb_vehicle.entry:abs_law',
        'abs = ewb_vehicle.entry:abs_law',
    ]},
)

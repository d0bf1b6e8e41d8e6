from setuptools import setup

package_name = 'ewb_plant'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name],
    package_data={package_name: ['py.typed', 'config/*.yaml']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', [package_name + '/config/ewb_nominal.yaml']),
    ],
    # Runtime dependencies are declared in package.xml (ROS) and requirements.txt (venv); listing
    # them here would make `setup.py develop` under colcon try to fetch them.
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='EWB corner module team',
    maintainer_email='ewb-corner-module@example.com',
    description=('EWB plant: full 5th-order model, exact simulator, motor driver '
                 'supervision, plant node'),
    license='Apache-2.0',
    # Each twice: `ewb-X` for a venv's bin/, `X` for `ros2 run ewb_plant X`.
    entry_points={'console_scripts': [
        'ewb-plant = ewb_plant.entry:plant',
        'plant = ewb_plant.entry:plant',
    ]},
)

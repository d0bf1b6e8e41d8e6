from setuptools import setup

package_name = 'ewb_controller'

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
    description=('EWB adaptive sliding-mode controller, mu estimators, reference '
                 "shaping, the paper's reference laws; controller and demand nodes"),
    license='Apache-2.0',
    # Each twice: `ewb-X` for a venv's bin/, `X` for `ros2 run ewb_controller X`.
    entry_points={'console_scripts': [
        'ewb-controller = ewb_controller.entry:controller',
        'controller = ewb_controller.entry:controller',
        'ewb-demand = ewb_controller.entry:demand',
        'demand = ewb_controller.entry:demand',
    ]},
)

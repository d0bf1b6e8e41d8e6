from setuptools import setup

package_name = 'ewb_controller'

setup(
    name=package_name,
    version='0.1.0',
    packages=[package_name, package_name + '.sim'],
    package_data={package_name: ['py.typed']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=False,
    maintainer='EWB corner module team',
    maintainer_email='ewb-corner-module@example.com',
    description='EWB adaptive sliding-mode controller, mu estimator and offline runner',
    license='Apache-2.0',
    # Nodes twice: `ewb-controller` for a venv, `controller` for `ros2 run ewb_controller ...`.
    entry_points={'console_scripts': [
        'ewb-sim = ewb_controller.sim.cli:main',
        'ewb-controller = ewb_controller.controller_node:main',
        'controller = ewb_controller.controller_node:main',
        'ewb-demand = ewb_controller.demand_node:main',
        'demand = ewb_controller.demand_node:main',
        'ewb-bringup = ewb_controller.bringup:main',
        'bringup = ewb_controller.bringup:main',
    ]},
)

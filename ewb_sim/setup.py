from setuptools import setup

package_name = 'ewb_sim'

setup(
    name=package_name,
    version='0.2.0',
    packages=[package_name, f'{package_name}.check'],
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
    description=('EWB offline simulator: scenario runner, metrics, paper reproduction, '
                 'plots, tuning'),
    license='Apache-2.0',
    # Each twice: `ewb-X` for a venv's bin/, `X` for `ros2 run ewb_sim X`.
    entry_points={'console_scripts': [
        'ewb-sim = ewb_sim.cli:main',
        'sim = ewb_sim.cli:main',
        'ewb-check = ewb_sim.check.cli:main',
        'check = ewb_sim.check.cli:main',
    ]},
)

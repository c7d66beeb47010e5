from setuptools import find_packages, setup

PACKAGE = 'replanner_world'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'numba', 'PyYAML', 'matplotlib', 'gymnasium',
                      'pettingzoo', 'mcap', 'mcap-ros2-support', 'replanner_msgs_py'],
    zip_safe=True,
    description='REPlanner world: grid rules, scenarios, metrics and the mission plot.',
    license='Apache-2.0',
    entry_points={'console_scripts': ['world_node = replanner_world.world_node:main',
                                      'world_control = replanner_world.operator_node:main']},
)

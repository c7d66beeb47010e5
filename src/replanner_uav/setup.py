from setuptools import find_packages, setup

PACKAGE = 'replanner_uav'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools', 'numpy', 'numba', 'PyYAML', 'tqdm', 'replanner_world',
                      'replanner_msgs_py'],
    zip_safe=True,
    description='REPlanner UAV: goal-conditioned Q-learning, contract wallet, market, CLI.',
    license='Apache-2.0',
    entry_points={'console_scripts': ['replanner = replanner_uav.cli:main',
                                     'uav_node = replanner_uav.uav_node:main']},
)

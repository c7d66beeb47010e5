from setuptools import find_packages, setup

PACKAGE = 'replanner_msgs_py'

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    description='REPlanner market messages: typed dataclasses with a strict JSON codec.',
    license='Apache-2.0',
    entry_points={'console_scripts': []},
)

from glob import glob

from setuptools import find_packages, setup

package_name = 'agvpm_bringup'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml') + glob('config/*.xml')),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='agvpm maintainers',
    maintainer_email='maintainers@agvpm.dev',
    description=('Motion-base controller, closed-loop monitor, maneuver publisher,'
                 ' launcher, recorder, player and tools for agvpm.'),
    license='Apache-2.0',
    tests_require=['pytest'],
    entry_points={
        'console_scripts': [
            'smoke = agvpm_bringup.tools.smoke:main',
            'demo = agvpm_bringup.tools.demo:main',
            'echo = agvpm_bringup.tools.echo:main',
            'pub = agvpm_bringup.tools.pub:main',
            'launch = agvpm_bringup.tools.launch:main',
            'monitor = agvpm_bringup.tools.monitor:main',
            'maneuver = agvpm_bringup.nodes.maneuver:main',
            'record = agvpm_bringup.tools.record:main',
            'play = agvpm_bringup.tools.play:main',
            'bag = agvpm_bringup.tools.bag:main',
            'analyze = agvpm_bringup.tools.analyze:main',
            'make_bags = agvpm_bringup.tools.make_bags:main',
            'plot = agvpm_bringup.tools.plot:main',
            'stop = agvpm_bringup.tools.service:stop',
            'resume = agvpm_bringup.tools.service:resume',
            'controller = agvpm_bringup.nodes.controller:main',
            'observer = agvpm_bringup.nodes.observer:main',
        ],
    },
)

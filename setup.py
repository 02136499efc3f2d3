"""Build and install stabilizer_ros (colcon with ament_python, or pip)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = 'stabilizer_ros'

# Everything a machine without a ROS install needs to run the package and its tests.
STANDALONE = [
    'ros-jazzy-rclpy', 'ros-jazzy-common-interfaces', 'ros-jazzy-rmw-fastrtps-cpp',
    'opencv-python-headless', 'numpy', 'rosbags', 'pyyaml', 'matplotlib', 'pytest',
    'ament-lint-flake8', 'ament-lint-pep257', 'flake8-builtins', 'flake8-comprehensions',
    'flake8-docstrings', 'flake8-import-order', 'flake8-quotes',
]

setup(
    name=PACKAGE,
    version='0.1.0',
    packages=find_packages(exclude=['test']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE]),
        ('share/' + PACKAGE, ['package.xml']),
        ('share/' + PACKAGE + '/config', glob('config/*.yaml') + glob('config/*.xml')),
        ('share/' + PACKAGE + '/launch', glob('launch/*.py')),
    ],
    install_requires=['setuptools'],
    # colcon test runs pytest when the 'test' extra names it (what ros2 pkg create writes).
    extras_require={'standalone': STANDALONE, 'test': ['pytest']},
    zip_safe=True,
    maintainer='stabilizer_ros maintainers',
    maintainer_email='maintainers@stabilizer-ros.invalid',
    description='Real-time video stabilization for multirotor cameras (ROS 2)',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'stabilizer_demo = stabilizer_ros.offline.demo:main',
            'stabilizer_benchmark = stabilizer_ros.bench.benchmark:main',
            'stabilizer_flight_benchmark = stabilizer_ros.bench.flight_benchmark:main',
            'stabilizer_node = stabilizer_ros.ros.stabilizer_node:main',
            'stabilizer_node_benchmark = stabilizer_ros.bench.node_benchmark:main',
            'stabilizer_soak = stabilizer_ros.bench.soak:main',
            'stabilizer_topic_benchmark = stabilizer_ros.bench.topic_benchmark:main',
            'stabilize_bag = stabilizer_ros.offline.stabilize_bag:main',
            'stabilize_video = stabilizer_ros.offline.stabilize_video:main',
            'stabilizer_evaluate = stabilizer_ros.evaluation.evaluate:main',
            'stabilizer_sweep = stabilizer_ros.evaluation.sweep:main',
            'stabilizer_compare = stabilizer_ros.evaluation.compare:main',
        ],
    },
)

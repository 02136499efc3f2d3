"""Launch the stabilizer node with the package's parameters file and remappable topics."""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from stabilizer_ros.bridge.settings import all_specs

# The compressed output's parameters (defaults from their specs), as launch arguments.
COMPRESSED = ('compressed_format', 'compressed_jpeg_quality', 'compressed_png_level')


def generate_launch_description() -> LaunchDescription:
    """
    Describe the launch: one ``stabilizer`` node.

    :return: the launch description
    """
    default_params = os.path.join(get_package_share_directory('stabilizer_ros'), 'config',
                                  'stabilizer.yaml')
    arguments = [
        DeclareLaunchArgument('params_file', default_value=default_params,
                              description='Parameters file of the stabilizer node'),
        DeclareLaunchArgument('input', default_value='image_raw',
                              description='Camera image topic to stabilize'),
        DeclareLaunchArgument('output', default_value='stabilized/image_raw',
                              description='Stabilized image topic (its camera_info and '
                              'compressed topics are its image_transport siblings)'),
        DeclareLaunchArgument('namespace', default_value='',
                              description='Namespace, one per camera'),
        DeclareLaunchArgument('use_sim_time', default_value='false',
                              description='Use the /clock topic (a bag played with --clock)'),
        DeclareLaunchArgument('input_compressed', default_value='false',
                              description='Subscribe <input>/compressed instead of <input>'),
    ]
    arguments += compressed_arguments()
    # Given after the parameters file, so they override it.
    switches = {name: ParameterValue(LaunchConfiguration(name), value_type=bool)
                for name in ('use_sim_time', 'input_compressed')}
    node = Node(
        package='stabilizer_ros', executable='stabilizer_node', name='stabilizer',
        namespace=LaunchConfiguration('namespace'), output='screen',
        parameters=[LaunchConfiguration('params_file'), switches, compressed_values()],
        remappings=[('image_raw', LaunchConfiguration('input')),
                    ('image_raw/compressed', [LaunchConfiguration('input'), '/compressed']),
                    ('stabilized/image_raw', LaunchConfiguration('output'))])
    return LaunchDescription(arguments + [node])


def compressed_arguments() -> list:
    """
    Declare the compressed output's parameters as launch arguments, defaulting as the node.

    :return: the argument declarations
    """
    specs = all_specs()
    return [DeclareLaunchArgument(name, default_value=str(specs[name].default),
                                  description=f'{specs[name].description} (overrides the '
                                  'parameters file)')
            for name in COMPRESSED]


def compressed_values() -> dict:
    """
    Give the node the compressed output's launch arguments, typed as its parameters.

    :return: parameter names to typed launch configurations
    """
    specs = all_specs()
    return {name: ParameterValue(LaunchConfiguration(name), value_type=specs[name].type)
            for name in COMPRESSED}

"""
``stabilizer_node``: the command line of the :class:`~stabilizer_ros.ros.node.StabilizerNode`.

It answers ``--help`` (before or after ``--ros-args``), checks parameters files and ROS
arguments so a mistake is one line and not a traceback, then spins the node until SIGINT or
SIGTERM, flushes the held frames and waits for their acknowledgements.
"""

import argparse
import re
import signal
import sys
import threading
from typing import List, Optional, Tuple

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from .node import StabilizerNode
from ..bridge.settings import read_params_document
from ..cli import first_line


_USAGE_EPILOG = """\
ROS arguments follow --ros-args, as for every ROS 2 node:
  -p NAME:=VALUE          set a parameter (every one: docs/parameters.md)
  --params-file FILE      read parameters from a YAML file (config/stabilizer.yaml)
  -r FROM:=TO             remap a topic, e.g. -r image_raw:=/camera/image_raw
  -r __ns:=/NAMESPACE     run in a namespace (one node per camera)
  --log-level LEVEL       debug, info, warn, error or fatal

example:
  stabilizer_node --ros-args --params-file config/stabilizer.yaml -r image_raw:=/camera/image_raw
"""


def _parser() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(
        prog='stabilizer_node', formatter_class=argparse.RawDescriptionHelpFormatter,
        description='Stabilize image_raw into stabilized/image_raw (ROS 2 node "stabilizer"); '
        'runs until Ctrl-C or SIGTERM.', epilog=_USAGE_EPILOG)


_ROS_ERRORS = (rclpy_implementation.RCLError, rclpy_implementation.RCLInvalidROSArgsError,
               rclpy_implementation.UnknownROSArgsError)


def _ros_message(error: BaseException) -> str:
    """Make an rcl error one readable line, without the C source locations."""
    if isinstance(error, rclpy_implementation.UnknownROSArgsError):
        unknown = first_line(error).strip('[]').replace("'", '')
        return f'unknown ROS arguments: {unknown}'
    return re.sub(r',? at /\S+:\d+', '', first_line(error))


def _command_line_problem(args: List[str]) -> Optional[Tuple[int, str]]:
    """
    Answer --help (before or after --ros-args), and check the parameters files and arguments.

    :param args: the whole command line, program name first
    :return: the exit status and the problem, or None when the node can start
    """
    parser = _parser()
    if '-h' in args[1:] or '--help' in args[1:]:
        parser.print_help()
        parser.exit(0)
    for position, argument in enumerate(args[:-1]):
        if argument == '--params-file':
            try:
                read_params_document(args[position + 1])
            except ValueError as error:
                return 1, str(error)
    try:
        own = remove_ros_args(args)[1:]
    except _ROS_ERRORS as error:
        return 2, f'{_ros_message(error)}; see stabilizer_node --help'
    parser.parse_args(own)
    return None


def main(args: Optional[List[str]] = None) -> int:
    """
    Run the node until SIGINT or SIGTERM, then flush, wait for acknowledgements and exit 0.

    rclpy's own signal handler would shut the context down before the held frames could be
    published, so the node takes the signals itself.

    :param args: command-line arguments, ``--ros-args ...`` included (``sys.argv`` by default)
    :return: process exit code: 0, 1 when a parameters file or value cannot be used, 2 on a
        usage mistake
    """
    args = list(sys.argv if args is None else args)
    problem = _command_line_problem(args)
    if problem is None:
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except _ROS_ERRORS as error:
            problem = 1, _ros_message(error)
    if problem is None:
        try:
            node = StabilizerNode()
        except (ParameterException, ValueError) as error:
            rclpy.try_shutdown()
            problem = 1, first_line(error)
    if problem is not None:
        print(f'stabilizer_node: error: {problem[1]}', file=sys.stderr)
        return problem[0]
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while not stop.is_set():
            executor.spin_once(timeout_sec=0.1)
        if not node.close():
            node.get_logger().warning('not every subscriber acknowledged the last frames')
    except ExternalShutdownException:
        node.close(timeout=0.0)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""ROS parameter descriptors built from the settings' field metadata."""

from typing import Any

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def descriptor(name: str, spec: Any) -> ParameterDescriptor:
    """
    Build the ROS descriptor of one parameter from its field metadata.

    :param name: the parameter name
    :param spec: its dataclass field
    :return: descriptor with type, description, range or choices and read-only flag
    """
    meta = spec.metadata
    result = ParameterDescriptor(name=name, type=_TYPES[type(spec.default)],
                                 description=meta['description'],
                                 read_only=meta['read_only'])
    if meta['choices'] is not None:
        result.additional_constraints = 'one of: ' + ', '.join(meta['choices'])
    if meta['low'] is not None and isinstance(spec.default, float):
        result.floating_point_range = [FloatingPointRange(
            from_value=float(meta['low']), to_value=float(meta['high']), step=0.0)]
    elif meta['low'] is not None:
        result.integer_range = [IntegerRange(from_value=int(meta['low']),
                                             to_value=int(meta['high']), step=1)]
    return result

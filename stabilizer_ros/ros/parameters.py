"""ROS parameter descriptors, made from the settings' specs."""

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

from ..core.config import ParameterSpec

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """
    Build the ROS descriptor of one parameter from its spec.

    :param spec: the parameter's spec
    :return: descriptor with type, description, range or choices and read-only flag
    """
    result = ParameterDescriptor(name=spec.name, type=_TYPES[spec.type],
                                 description=spec.description, read_only=spec.read_only)
    if spec.choices is not None:
        result.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if spec.low is not None and spec.type is float:
        result.floating_point_range = [FloatingPointRange(
            from_value=float(spec.low), to_value=float(spec.high), step=0.0)]
    elif spec.low is not None:
        result.integer_range = [IntegerRange(from_value=int(spec.low),
                                             to_value=int(spec.high), step=1)]
    return result

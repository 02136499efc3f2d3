"""
The node's ROS parameters: the core's configuration fields, plus the node's own.

Each parameter's descriptor (description, range, choices, read-only) is built from the core
config's field metadata, so the node, ``config/stabilizer.yaml`` and the offline tools agree.
"""

from dataclasses import dataclass, field, fields
from typing import Any, Dict, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType)

from .core import parameter_specs, StabilizerConfig
from .core.config import option, Validated

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}


@dataclass(frozen=True)
class NodeConfig(Validated):
    """Settings of the node itself, beside the core's."""

    flush_timeout: float = option(1.0, 'Seconds without input after which held frames are '
                                  'flushed, so a dead link strands nothing', low=0.05,
                                  high=60.0)
    input_compressed: bool = option(False, 'Subscribe image_raw/compressed '
                                    '(CompressedImage) instead of image_raw (Image)',
                                    read_only=True)
    queue_size: int = option(60, 'Frames waiting for processing; beyond it the oldest is '
                             'dropped and counted', low=1, high=1000, read_only=True)


def all_specs() -> Dict[str, Any]:
    """
    Return every parameter's dataclass field: the core's dotted names, then the node's.

    :return: mapping of parameter names to :class:`dataclasses.Field`
    """
    specs = dict(parameter_specs())
    specs.update({spec.name: spec for spec in fields(NodeConfig)})
    return specs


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


@dataclass(frozen=True)
class Settings:
    """The core's configuration and the node's, validated together."""

    core: StabilizerConfig = field(default_factory=StabilizerConfig)
    node: NodeConfig = field(default_factory=NodeConfig)

    def with_values(self, values: Mapping[str, Any]) -> 'Settings':
        """
        Return validated settings with some parameters changed.

        :param values: parameter names to new values
        :return: the new settings
        :raises ValueError: on an unknown name or an invalid or inconsistent value
        """
        node_names = {spec.name for spec in fields(NodeConfig)}
        node_values = {k: v for k, v in values.items() if k in node_names}
        core_values = {k: v for k, v in values.items() if k not in node_names}
        node = self.node
        if node_values:
            node = NodeConfig(**{**{s.name: getattr(node, s.name) for s in fields(NodeConfig)},
                                 **node_values})
        return Settings(self.core.with_values(core_values), node)

"""
Every setting of the node and the offline tools, and the parameters file they share.

The core's configuration fields (``freeze.max_scale``, ...) plus the node's own settings, with
the same metadata the node's parameter descriptors are built from. ROS-free, so the offline
tools read ``config/stabilizer.yaml`` exactly as the node does.
"""

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, Mapping, Union

import yaml

from .core import parameter_specs, StabilizerConfig
from .core.config import option, Validated

NODE_NAME = 'stabilizer'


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
            current = {spec.name: getattr(node, spec.name) for spec in fields(NodeConfig)}
            node = NodeConfig(**{**current, **node_values})
        return Settings(self.core.with_values(core_values), node)


def load_params_file(path: Union[str, Path]) -> Settings:
    """
    Read the node's section of a ROS 2 parameters file (``stabilizer:`` or ``/**:``).

    Nested keys are joined with dots, as ROS does; ``qos_overrides`` are the middleware's
    business and are skipped.

    :param path: the YAML file
    :return: the validated settings
    :raises ValueError: when the file has no section for the node, or a bad value or name
    """
    document = yaml.safe_load(Path(path).read_text()) or {}
    for key in (NODE_NAME, '/' + NODE_NAME, '/**'):
        section = document.get(key)
        if isinstance(section, dict) and 'ros__parameters' in section:
            values = _flatten('', section['ros__parameters'] or {})
            values = {k: v for k, v in values.items() if not k.startswith('qos_overrides.')}
            return Settings().with_values(values)
    raise ValueError(f'{path} has no "{NODE_NAME}:" (or "/**:") section with ros__parameters')


def _flatten(prefix: str, values: Mapping[str, Any]) -> Dict[str, Any]:
    flat: Dict[str, Any] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        flat.update(_flatten(name + '.', value) if isinstance(value, dict) else {name: value})
    return flat

"""
Every setting of the node and the offline tools, and the parameters file they share.

The core's configuration fields (``freeze.max_scale``, ...) plus the node's own settings, each
with the :class:`~stabilizer_ros.core.config.ParameterSpec` the node's parameter descriptors,
``config/stabilizer.yaml`` and ``docs/parameters.md`` are made from. ROS-free, so the offline
tools read ``config/stabilizer.yaml`` exactly as the node does.
"""

from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Dict, Mapping, Union

import yaml

from .conversions import DEFAULT_MAX_PIXELS
from ..core import parameter_specs, StabilizerConfig
from ..core.config import option, ParameterSpec, spec_of, Validated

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
    max_image_pixels: int = option(DEFAULT_MAX_PIXELS, 'Most pixels (width x height) an input '
                                   'image may have; a larger one is refused before it is '
                                   'decoded (a decompression bomb)', low=256,
                                   high=1_000_000_000)
    queue_size: int = option(60, 'Frames waiting for processing; beyond it the oldest is '
                             'dropped and counted', low=1, high=1000, read_only=True)
    # Named after compressed_image_transport's format, jpeg_quality and png_level (same
    # defaults and ranges), prefixed: the node's settings are flat.
    compressed_format: str = option('jpeg', 'Encoding of stabilized/image_raw/compressed, '
                                    'published only while subscribed', choices=('jpeg', 'png'))
    compressed_jpeg_quality: int = option(95, 'JPEG quality of the compressed output (higher '
                                          'is better and larger)', low=1, high=100)
    compressed_png_level: int = option(3, 'PNG compression level of the compressed output '
                                       '(higher is smaller and slower)', low=0, high=9)


def all_specs() -> Dict[str, ParameterSpec]:
    """
    Return every parameter's spec: the core's dotted names, then the node's.

    :return: mapping of parameter names to specs, in declaration order
    """
    specs = dict(parameter_specs())
    specs.update({each.name: spec_of(each) for each in fields(NodeConfig)})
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
    :raises ValueError: when the file is missing, is not YAML, has no section for the node, or
        holds a bad value or name
    """
    document = read_params_document(path)
    for key in (NODE_NAME, '/' + NODE_NAME, '/**'):
        section = document.get(key)
        if isinstance(section, dict) and 'ros__parameters' in section:
            parameters = section['ros__parameters'] or {}
            if not isinstance(parameters, dict):
                raise ValueError(f'{path}: {key}: ros__parameters must map names to values, '
                                 f'not be a {type(parameters).__name__}')
            values = _flatten('', parameters)
            values = {k: v for k, v in values.items() if not k.startswith('qos_overrides.')}
            return Settings().with_values(values)
    raise ValueError(f'{path} has no "{NODE_NAME}:" (or "/**:") section with ros__parameters')


def read_params_document(path: Union[str, Path]) -> Dict[str, Any]:
    """
    Read a ROS 2 parameters file as YAML and check that it is a mapping of node names.

    :param path: the YAML file
    :return: the document (empty when the file is)
    :raises ValueError: when the file is missing or unreadable, is not YAML, or is not a
        mapping, each said in one line
    """
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ValueError(f'no such file: {path}') from None
    except (OSError, UnicodeDecodeError) as error:
        raise ValueError(f'cannot read the parameters file {path}: {error}') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as error:
        mark = getattr(error, 'problem_mark', None)
        where = f' at line {mark.line + 1}' if mark is not None else ''
        problem = getattr(error, 'problem', None) or str(error).splitlines()[0]
        raise ValueError(f'{path} is not valid YAML{where}: {problem}') from None
    if document is None:
        return {}
    if not isinstance(document, dict):
        raise ValueError(f'{path} holds a YAML {type(document).__name__}, not a parameters '
                         f'file: it must map "{NODE_NAME}:" (or "/**:") to ros__parameters')
    return document


def _flatten(prefix: str, values: Mapping[str, Any]) -> Dict[str, Any]:
    flat: Dict[str, Any] = {}
    for key, value in values.items():
        name = f'{prefix}{key}'
        flat.update(_flatten(name + '.', value) if isinstance(value, dict) else {name: value})
    return flat

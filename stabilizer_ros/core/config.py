"""
Validated, frozen configuration of the stabilizer.

Every field carries its description and its range or choices in ``metadata``; validation, the
node's parameter descriptors and ``config/stabilizer.yaml`` all read them, so a name such as
``freeze.max_scale`` means one thing everywhere.
"""

from dataclasses import dataclass, field, fields, replace
from typing import Any, Dict, Iterator, Mapping, Tuple

Value = Any


def option(default: Value, description: str, *, low: float = None, high: float = None,
           choices: Tuple[str, ...] = None, read_only: bool = False) -> Any:
    """
    Declare a configuration field with its description and its valid values.

    :param default: the default value; its type is the field's type
    :param description: one line for users
    :param low: smallest valid value (numbers)
    :param high: largest valid value (numbers)
    :param choices: the valid strings
    :param read_only: True when a change needs a restart
    :return: the dataclass field
    """
    metadata = {'description': description, 'low': low, 'high': high, 'choices': choices,
                'read_only': read_only}
    return field(default=default, metadata=metadata)


class Validated:
    """Mixin: check every field against its metadata after construction; ``prefix`` names it."""

    prefix = ''

    def __post_init__(self) -> None:
        for spec in fields(self):
            value = getattr(self, spec.name)
            if type(spec.default) is float and type(value) is int:
                value = float(value)
                object.__setattr__(self, spec.name, value)
            prefix = type(self).prefix
            _check(f'{prefix}.{spec.name}' if prefix else spec.name, value, spec)


def _check(name: str, value: Value, spec: Any) -> None:
    expected = type(spec.default)
    if type(value) is not expected:
        raise ValueError(f'{name} must be a {expected.__name__}, got {value!r}')
    meta = spec.metadata
    if meta['choices'] is not None and value not in meta['choices']:
        raise ValueError(f'{name} must be one of {", ".join(meta["choices"])}, got {value!r}')
    if meta['low'] is not None and not meta['low'] <= value <= meta['high']:
        raise ValueError(f'{name} must be in [{meta["low"]}, {meta["high"]}], got {value!r}')


@dataclass(frozen=True)
class EstimationConfig(Validated):
    """How inter-frame motion is measured."""

    prefix = 'estimation'
    method: str = option('klt', 'Feature method: klt tracking, orb/sift/surf matching',
                         choices=('klt', 'orb', 'sift', 'surf'))
    model: str = option('similarity', 'Motion model fitted with RANSAC',
                        choices=('similarity', 'translation', 'affine'))
    max_features: int = option(120, 'Most feature points detected per frame',
                               low=10, high=5000)
    scale: float = option(0.5, 'Estimation runs on a copy downscaled by this factor',
                          low=0.1, high=1.0)
    ransac_threshold: float = option(2.0, 'RANSAC inlier distance, full-resolution pixels',
                                     low=0.1, high=50.0)


@dataclass(frozen=True)
class FreezeConfig(Validated):
    """When a frame counts as a freeze or jump, so its motion is kept out of the filter."""

    prefix = 'freeze'
    max_scale: float = option(1.06, 'Inter-frame scale outside [1/max, max] is a jump',
                              low=1.001, high=10.0)
    max_rotation: float = option(0.08, 'Inter-frame |roll| above this (rad) is a jump',
                                 low=0.001, high=3.14159)
    max_tx_ratio: float = option(0.1, 'Inter-frame |tx| above this fraction of the width',
                                 low=0.001, high=1.0)
    max_ty_ratio: float = option(0.1, 'Inter-frame |ty| above this fraction of the height',
                                 low=0.001, high=1.0)
    repeat_threshold: float = option(0.5, 'Mean absolute grey difference (0-255) under '
                                     'which a frame repeats the previous one; 0 disables',
                                     low=0.0, high=50.0)
    max_stamp_gap: float = option(3.0, 'A stamp gap over this many median frame periods',
                                  low=1.01, high=1000.0)
    min_inliers: int = option(12, 'Fewer RANSAC inliers than this is a failed estimate',
                              low=3, high=5000)


@dataclass(frozen=True)
class IntentionConfig(Validated):
    """The motion-intention low-pass filter over the cumulative path."""

    prefix = 'intention'
    window_before: int = option(11, 'Past frames in the filter window', low=0, high=500)
    window_after: int = option(11, 'Future frames in the window, and so the output delay',
                               low=0, high=500)
    filter: str = option(  # noqa: A003, the ROS name
        'crop_aware', 'crop_aware: a smoothing kept inside what the crop hides; '
        'moving_average (the paper) or gaussian: window weights, then the clamp',
        choices=('crop_aware', 'moving_average', 'gaussian'))


@dataclass(frozen=True)
class CompensationConfig(Validated):
    """How the correction is applied to the delayed frame."""

    prefix = 'compensation'
    border: str = option('crop_zoom', 'crop_zoom hides borders with a fixed zoom and clamps '
                         'the correction; black, replicate and reflect fill them',
                         choices=('crop_zoom', 'black', 'replicate', 'reflect'))
    zoom: float = option(1.1, 'Fixed zoom about the centre applied to every output frame',
                         low=1.0, high=3.0)


_SECTIONS = {'estimation': EstimationConfig, 'freeze': FreezeConfig,
             'intention': IntentionConfig, 'compensation': CompensationConfig}


@dataclass(frozen=True)
class StabilizerConfig:
    """The whole configuration; ``config.freeze.max_scale`` is parameter ``freeze.max_scale``."""

    estimation: EstimationConfig = field(default_factory=EstimationConfig)
    freeze: FreezeConfig = field(default_factory=FreezeConfig)
    intention: IntentionConfig = field(default_factory=IntentionConfig)
    compensation: CompensationConfig = field(default_factory=CompensationConfig)

    def __post_init__(self) -> None:
        if self.freeze.min_inliers > self.estimation.max_features:
            raise ValueError(f'freeze.min_inliers ({self.freeze.min_inliers}) must not exceed '
                             f'estimation.max_features ({self.estimation.max_features})')

    def to_flat(self) -> Dict[str, Value]:
        """
        Return every value under its dotted parameter name.

        :return: mapping such as ``{'freeze.max_scale': 1.06, ...}``
        """
        return {name: getattr(getattr(self, section), key)
                for name, (section, key, _) in _flat_specs()}

    def with_values(self, values: Mapping[str, Value]) -> 'StabilizerConfig':
        """
        Return a validated copy with some dotted parameters changed.

        :param values: mapping of dotted names to new values
        :return: the new configuration
        :raises ValueError: on an unknown name or an invalid or inconsistent value
        """
        known = dict(_flat_specs())
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ValueError(f'unknown parameter(s): {", ".join(unknown)}')
        sections = {}
        for section_name, section_type in _SECTIONS.items():
            changes = {key: values[f'{section_name}.{key}']
                       for key in (spec.name for spec in fields(section_type))
                       if f'{section_name}.{key}' in values}
            current = getattr(self, section_name)
            sections[section_name] = replace(current, **changes) if changes else current
        return StabilizerConfig(**sections)


def _flat_specs() -> Iterator[Tuple[str, Tuple[str, str, Any]]]:
    for section_name, section_type in _SECTIONS.items():
        for spec in fields(section_type):
            yield f'{section_name}.{spec.name}', (section_name, spec.name, spec)


def parameter_specs() -> Dict[str, Any]:
    """
    Return the dataclass field of every dotted parameter, with its default and metadata.

    :return: mapping of dotted names to :class:`dataclasses.Field`
    """
    return {name: spec for name, (_, _, spec) in _flat_specs()}

"""Configuration: the paper's defaults, validation, dotted names and flattening."""

import dataclasses

import pytest

from stabilizer_ros.core import (CompensationConfig, EstimationConfig, FreezeConfig,
                                 ImuConfig, IntentionConfig, parameter_specs, StabilizerConfig)

SECTIONS = {'estimation': EstimationConfig, 'freeze': FreezeConfig,
            'intention': IntentionConfig, 'compensation': CompensationConfig, 'imu': ImuConfig}


def value_of(config, name):
    """Return the value of a dotted parameter of ``config``."""
    section, key = name.split('.')
    return getattr(getattr(config, section), key)


def test_defaults_are_the_papers():
    """The default limits, window, method and model are the paper's."""
    config = StabilizerConfig()
    assert config.freeze.max_scale == 1.06
    assert config.freeze.max_rotation == 0.08
    assert config.freeze.max_tx_ratio == 0.1
    assert config.freeze.max_ty_ratio == 0.1
    assert config.intention.window_before == 11
    assert config.intention.window_after == 11
    assert config.estimation.method == 'klt'
    assert config.estimation.model == 'similarity'


@pytest.mark.parametrize('values, name', [
    ({'freeze.max_scale': 1.0}, 'freeze.max_scale'),
    ({'freeze.max_scale': 10.5}, 'freeze.max_scale'),
    ({'freeze.max_rotation': 4.0}, 'freeze.max_rotation'),
    ({'freeze.max_tx_ratio': 0.0}, 'freeze.max_tx_ratio'),
    ({'freeze.max_ty_ratio': 1.5}, 'freeze.max_ty_ratio'),
    ({'freeze.repeat_threshold': -0.1}, 'freeze.repeat_threshold'),
    ({'freeze.max_stamp_gap': 1.0}, 'freeze.max_stamp_gap'),
    ({'freeze.min_inliers': 2}, 'freeze.min_inliers'),
    ({'estimation.scale': 0.05}, 'estimation.scale'),
    ({'estimation.max_features': 9}, 'estimation.max_features'),
    ({'estimation.ransac_threshold': 60.0}, 'estimation.ransac_threshold'),
    ({'intention.window_before': -1}, 'intention.window_before'),
    ({'intention.window_after': 501}, 'intention.window_after'),
    ({'compensation.zoom': 0.9}, 'compensation.zoom'),
], ids=lambda param: str(param))
def test_out_of_range_value_is_rejected(values, name):
    """A value outside its range raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=name.replace('.', r'\.')):
        StabilizerConfig().with_values(values)


@pytest.mark.parametrize('values, name', [
    ({'estimation.method': 'brisk'}, 'estimation.method'),
    ({'estimation.method': 'KLT'}, 'estimation.method'),
    ({'estimation.model': 'homography'}, 'estimation.model'),
    ({'intention.filter': 'median'}, 'intention.filter'),
    ({'compensation.border': 'wrap'}, 'compensation.border'),
])
def test_unknown_choice_is_rejected(values, name):
    """A value that is not one of the choices raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=name.replace('.', r'\.')):
        StabilizerConfig().with_values(values)


@pytest.mark.parametrize('values, name', [
    ({'intention.window_after': 11.0}, 'intention.window_after'),
    ({'intention.window_before': '11'}, 'intention.window_before'),
    ({'freeze.min_inliers': True}, 'freeze.min_inliers'),
    ({'freeze.max_scale': '1.06'}, 'freeze.max_scale'),
    ({'freeze.max_rotation': None}, 'freeze.max_rotation'),
    ({'estimation.method': 1}, 'estimation.method'),
    ({'compensation.zoom': True}, 'compensation.zoom'),
])
def test_wrong_type_is_rejected(values, name):
    """A value of the wrong type raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=name.replace('.', r'\.')):
        StabilizerConfig().with_values(values)


def test_section_validates_on_construction():
    """Building a section directly validates it under its dotted names."""
    with pytest.raises(ValueError, match=r'freeze\.max_scale'):
        FreezeConfig(max_scale=0.5)
    with pytest.raises(ValueError, match=r'estimation\.method'):
        EstimationConfig(method='fast')
    with pytest.raises(ValueError, match=r'intention\.window_before'):
        IntentionConfig(window_before=2.0)
    with pytest.raises(ValueError, match=r'compensation\.border'):
        CompensationConfig(border='mirror')


@pytest.mark.parametrize('values', [
    {'freeze.min_inliers': 200},
    {'estimation.max_features': 11},
    {'estimation.max_features': 50, 'freeze.min_inliers': 51},
])
def test_min_inliers_must_not_exceed_max_features(values):
    """More required inliers than detected features is rejected, naming both parameters."""
    with pytest.raises(ValueError, match=r'freeze\.min_inliers') as error:
        StabilizerConfig().with_values(values)
    assert 'estimation.max_features' in str(error.value)
    with pytest.raises(ValueError, match=r'freeze\.min_inliers'):
        StabilizerConfig(estimation=EstimationConfig(max_features=20),
                         freeze=FreezeConfig(min_inliers=21))


def test_min_inliers_equal_to_max_features_is_allowed():
    """The consistency check allows min_inliers == max_features."""
    config = StabilizerConfig().with_values({'estimation.max_features': 40,
                                             'freeze.min_inliers': 40})
    assert (config.estimation.max_features, config.freeze.min_inliers) == (40, 40)


def test_range_ends_are_inclusive():
    """Values exactly at the ends of a range are accepted."""
    specs = parameter_specs()
    for name in ('freeze.max_scale', 'estimation.scale', 'intention.window_after',
                 'compensation.zoom'):
        for end in ('low', 'high'):
            value = specs[name].type(getattr(specs[name], end))
            assert value_of(StabilizerConfig().with_values({name: value}), name) == value


def test_with_values_changes_only_what_it_names():
    """with_values returns a changed copy; the original and other values stay as they were."""
    original = StabilizerConfig()
    changed = original.with_values({'freeze.max_scale': 1.2, 'estimation.method': 'orb',
                                    'intention.window_after': 0})
    assert changed.freeze.max_scale == 1.2
    assert changed.estimation.method == 'orb'
    assert changed.intention.window_after == 0
    assert original == StabilizerConfig()
    assert {name for name in parameter_specs()
            if value_of(original, name) != value_of(changed, name)} == {
        'freeze.max_scale', 'estimation.method', 'intention.window_after'}
    assert original.with_values({}) == original


def test_with_values_rejects_unknown_names():
    """An unknown dotted name raises ValueError naming it, even next to valid ones."""
    with pytest.raises(ValueError, match=r'freeze\.max_scal\b'):
        StabilizerConfig().with_values({'freeze.max_scal': 1.1, 'freeze.max_rotation': 0.1})
    with pytest.raises(ValueError, match='max_scale'):
        StabilizerConfig().with_values({'max_scale': 1.1})


def test_config_is_frozen():
    """Configurations cannot be changed in place."""
    config = StabilizerConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.freeze.max_scale = 2.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.freeze = FreezeConfig()


def test_int_is_coerced_to_float_for_float_fields():
    """An int given for a float parameter is stored as a float."""
    config = StabilizerConfig().with_values({'freeze.max_scale': 2, 'compensation.zoom': 1})
    assert type(config.freeze.max_scale) is float and config.freeze.max_scale == 2.0
    assert type(config.compensation.zoom) is float and config.compensation.zoom == 1.0
    assert type(FreezeConfig(max_rotation=1).max_rotation) is float


def test_specs_name_every_field_by_its_dotted_name():
    """parameter_specs has exactly the dotted names of the sections' fields, with defaults."""
    specs = parameter_specs()
    expected_names = {f'{section}.{spec.name}' for section, section_type in SECTIONS.items()
                      for spec in dataclasses.fields(section_type)}
    assert set(specs) == expected_names
    assert all(spec.name == name for name, spec in specs.items())
    assert all(value_of(StabilizerConfig(), name) == spec.default
               for name, spec in specs.items())


def test_parameter_specs_are_self_consistent():
    """Every parameter has a description, and its default satisfies its range or choices."""
    for name, spec in parameter_specs().items():
        assert isinstance(spec.description, str) and spec.description, name
        assert spec.check(spec.default) == spec.default, name
        if spec.choices is not None:
            assert spec.default in spec.choices, name
        if spec.low is not None:
            assert spec.low <= spec.default <= spec.high, name

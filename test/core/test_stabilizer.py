"""The streaming stabilizer: ordering, delay, quality, formats, borders, segments, errors."""

import math

import cv2
import numpy as np
import pytest

from stabilizer_ros.core import image_center, Motion, Stabilizer, StabilizerConfig
from stabilizer_ros.core.stabilizer import STAGES
from stabilizer_ros.evaluation import paper_metrics as metrics
from stabilizer_ros.evaluation.synthetic import FreezeBurst, ShakySequence


def configured(**values):
    """Return the default configuration with dotted values given as ``section__name``."""
    return StabilizerConfig().with_values({name.replace('__', '.'): value
                                           for name, value in values.items()})


def source_corners(warp, width, height):
    """Return the input-frame points that the output frame's corners are taken from."""
    corners = np.array([[0, 0, 1], [width - 1, 0, 1], [0, height - 1, 1],
                        [width - 1, height - 1, 1]], dtype=np.float64).T
    return (np.linalg.inv(np.vstack([warp, [0.0, 0.0, 1.0]])) @ corners)[:2]


def wanted_correction(frame):
    """Return the unclamped correction ``intention ∘ path⁻¹`` of an output frame."""
    return frame.path.inverse().then(frame.intention)


def is_clamped(frame):
    """Tell whether the applied correction differs from the wanted one."""
    return not np.allclose(frame.correction.vector(), wanted_correction(frame).vector(),
                           atol=1e-9)


def test_one_output_per_input_in_order(shaky_small, shaky_small_run):
    """Every input comes out once, in order, with its index and stamp."""
    assert [frame.index for frame in shaky_small_run] == list(range(len(shaky_small)))
    assert [frame.stamp for frame in shaky_small_run] == [float(s) for s in shaky_small.stamps]


@pytest.mark.parametrize('window_after', [11, 3, 0])
def test_outputs_are_exactly_window_after_frames_late(window_after, shaky_small_frames):
    """Push returns nothing for window_after pushes, then one frame each; flush the rest."""
    stabilizer = Stabilizer(configured(intention__window_after=window_after))
    frames = shaky_small_frames[:30]
    for count, (image, stamp) in enumerate(frames):
        outputs = stabilizer.push(image, stamp)
        if count < window_after:
            assert outputs == []
        else:
            assert [frame.index for frame in outputs] == [count - window_after]
            assert outputs[0].stamp == frames[count - window_after][1]
    rest = stabilizer.flush()
    assert [frame.index for frame in rest] == list(range(30 - window_after, 30))
    assert stabilizer.flush() == []


def test_jitter_is_attenuated_and_itf_rises(shaky_small, shaky_small_run):
    """The stabilized path's jitter is under a tenth of the raw one and the ITF improves."""
    kept = [frame.index for frame in shaky_small_run if not frame.freeze.frozen and frame.index]
    assert len(kept) == len(shaky_small) - 1
    stabilized = [shaky_small.true_path[frame.index].then(frame.correction)
                  for frame in shaky_small_run]
    raw_jitter = metrics.jitter(shaky_small.true_path, shaky_small.intended_path, kept)
    attenuation = metrics.jitter(stabilized, shaky_small.intended_path, kept) / raw_jitter
    assert raw_jitter > 1.0
    assert attenuation < 0.1
    before = metrics.itf(image for image, _ in shaky_small)
    after = metrics.itf(frame.image for frame in shaky_small_run)
    assert after > before + 1.0


def test_correction_brings_the_frame_onto_the_intention(shaky_small_run):
    """An unclamped correction maps the frame's path onto its intention."""
    unclamped = [frame for frame in shaky_small_run if not is_clamped(frame)]
    assert len(unclamped) >= 0.9 * len(shaky_small_run)
    for frame in unclamped:
        assert frame.path.then(frame.correction).vector() == pytest.approx(
            frame.intention.vector(), abs=1e-9)


def test_warp_is_correction_then_zoom_and_is_what_was_applied(shaky_small_frames,
                                                              shaky_small_run):
    """The warp is the correction then the zoom, and the output is the input warped by it."""
    height, width = shaky_small_frames[0][0].shape[:2]
    zoom = Motion(scale=StabilizerConfig().compensation.zoom)
    for frame in shaky_small_run[::9]:
        expected = frame.correction.then(zoom).matrix(image_center(width, height))[:2]
        np.testing.assert_allclose(frame.warp, expected, atol=1e-9)
        image = shaky_small_frames[frame.index][0]
        warped = cv2.warpAffine(image, frame.warp, (width, height), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_REPLICATE)
        np.testing.assert_array_equal(frame.image, warped)


def test_zero_windows_leave_frames_uncorrected(shaky_small_frames, run_stabilizer):
    """With the paper's filter and no past or future frames nothing is corrected."""
    outputs = run_stabilizer(shaky_small_frames[:20],
                             configured(intention__window_before=0, intention__window_after=0,
                                        intention__filter='moving_average'))
    for frame in outputs:
        assert frame.correction.vector() == pytest.approx(np.zeros(4), abs=1e-12)


@pytest.mark.parametrize('encoding', ['mono8', 'mono8_hw1', 'mono16', 'bgr8', 'bgra8'])
def test_dtype_and_shape_are_preserved(encoding, shaky_small_frames, run_stabilizer):
    """Output images keep the input's dtype, shape and value range, and motion is measured."""
    convert = {
        'mono8': lambda image: cv2.cvtColor(image, cv2.COLOR_BGR2GRAY),
        'mono8_hw1': lambda image: cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)[:, :, None],
        'mono16': lambda image: cv2.cvtColor(image, cv2.COLOR_BGR2GRAY).astype(np.uint16) * 257,
        'bgr8': lambda image: image,
        'bgra8': lambda image: cv2.cvtColor(image, cv2.COLOR_BGR2BGRA),
    }[encoding]
    frames = [(convert(image), stamp) for image, stamp in shaky_small_frames[:24]]
    outputs = run_stabilizer(frames)
    assert len(outputs) == len(frames)
    for frame, (image, _) in zip(outputs, frames):
        assert frame.image.dtype == image.dtype
        assert frame.image.shape == image.shape
    assert all(frame.estimate.status == 'ok' for frame in outputs[1:])
    assert not any(frame.freeze.frozen for frame in outputs)
    if encoding == 'mono16':
        assert max(int(frame.image.max()) for frame in outputs) > 255 * 100
    if encoding == 'bgra8':
        assert all((frame.image[:, :, 3] == 255).all() for frame in outputs)


@pytest.mark.parametrize('filter_name', ['moving_average', 'crop_aware'])
@pytest.mark.parametrize('zoom', [1.0, 1.02, 1.05])
def test_crop_zoom_never_shows_the_border(zoom, filter_name, very_shaky_small, run_stabilizer):
    """In crop_zoom every output pixel comes from inside the input frame, whatever the filter."""
    width, height = very_shaky_small.width, very_shaky_small.height
    outputs = run_stabilizer(very_shaky_small, configured(compensation__zoom=zoom,
                                                          intention__filter=filter_name))
    clamped = sum(map(is_clamped, outputs))
    if filter_name == 'moving_average':
        assert clamped > 0
    else:  # the crop-aware intention stays inside what the crop hides, up to rounding
        assert clamped <= 0.05 * len(outputs)
    white = np.full((height, width), 255, np.uint8)
    for frame in outputs:
        corners = source_corners(frame.warp, width, height)
        assert corners.min() >= -1e-6
        assert corners[0].max() <= width - 1 + 1e-6 and corners[1].max() <= height - 1 + 1e-6
        shown = cv2.warpAffine(white, frame.warp, (width, height), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        assert shown.min() > 0
    for frame in filter(is_clamped, outputs):
        wanted = wanted_correction(frame).vector()
        applied = frame.correction.vector()
        fraction = applied @ wanted / (wanted @ wanted)
        assert 0.0 <= fraction < 1.0
        assert applied == pytest.approx(fraction * wanted, abs=1e-9)


def test_black_border_shows_zeros_under_a_big_correction(very_shaky_small, run_stabilizer):
    """In black mode without zoom a large correction uncovers zero pixels at the border."""
    frames = [(np.maximum(image, 1), stamp) for image, stamp in very_shaky_small]
    outputs = run_stabilizer(frames, configured(compensation__border='black',
                                                compensation__zoom=1.0))
    assert not any(is_clamped(frame) for frame in outputs)
    width, height = very_shaky_small.width, very_shaky_small.height
    outside = [frame for frame in outputs
               if (source_corners(frame.warp, width, height)[0].min() < -2.0)]
    assert outside
    for frame in outside:
        assert (frame.image == 0).all(axis=2).any()


@pytest.mark.parametrize('change', ['smaller', 'mono'])
def test_size_change_breaks_the_segment(change, shaky_small_frames):
    """A change of size or channels flushes the held frames in that push and starts afresh."""
    stabilizer = Stabilizer()
    held_back = stabilizer.config.intention.window_after
    first, second = shaky_small_frames[:15], shaky_small_frames[15:35]
    if change == 'smaller':
        second = [(cv2.resize(image, (160, 120), interpolation=cv2.INTER_AREA), stamp)
                  for image, stamp in second]
    else:
        second = [(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY), stamp) for image, stamp in second]
    outputs = []
    for image, stamp in first:
        outputs.extend(stabilizer.push(image, stamp))
    breaking = stabilizer.push(*second[0])
    assert [frame.index for frame in breaking] == list(range(15 - held_back, 15))
    assert all(frame.image.shape == first[0][0].shape for frame in breaking)
    assert stabilizer.segment_breaks == {'size_changed': 1}
    outputs.extend(breaking)
    for image, stamp in second[1:]:
        outputs.extend(stabilizer.push(image, stamp))
    outputs.extend(stabilizer.flush())
    assert [frame.index for frame in outputs] == list(range(35))
    restarted = outputs[15]
    assert restarted.estimate.status == 'first_frame' and restarted.path == Motion()
    assert restarted.image.shape == second[0][0].shape
    assert all(frame.estimate.status == 'ok' for frame in outputs[16:])


def test_stamp_going_backwards_breaks_the_segment(shaky_small_frames):
    """A stamp earlier than the last flushes the held frames and starts a new segment."""
    stabilizer = Stabilizer(configured(intention__window_after=4))
    frames = shaky_small_frames[:20]
    outputs = []
    for image, stamp in frames[:10]:
        outputs.extend(stabilizer.push(image, stamp))
    outputs.extend(stabilizer.push(frames[10][0], frames[9][1]))
    assert stabilizer.segment_breaks == {}
    breaking = stabilizer.push(frames[11][0], frames[2][1])
    assert [frame.index for frame in breaking] == [7, 8, 9, 10]
    assert stabilizer.segment_breaks == {'stamp_backwards': 1}
    outputs.extend(breaking)
    for image, stamp in frames[12:]:
        outputs.extend(stabilizer.push(image, stamp - 1.0))
    outputs.extend(stabilizer.flush())
    assert [frame.index for frame in outputs] == list(range(20))
    assert outputs[11].estimate.status == 'first_frame' and outputs[11].path == Motion()
    assert outputs[11].stamp == frames[2][1]


@pytest.mark.parametrize('kind', ['list', 'two_channels', 'tiny', 'float32', 'bgr16', '4d',
                                  'nan_stamp', 'inf_stamp', 'text_stamp', 'none_stamp'])
def test_bad_input_raises_and_changes_nothing(kind, shaky_small_frames, run_stabilizer):
    """Unusable input raises ValueError, and the stream goes on as if it had not been pushed."""
    image, stamp = shaky_small_frames[5]
    bad_image, bad_stamp = {
        'list': (image.tolist(), stamp),
        'two_channels': (image[:, :, :2].copy(), stamp),
        'tiny': (np.zeros((8, 8), np.uint8), stamp),
        'float32': (image.astype(np.float32), stamp),
        'bgr16': (image.astype(np.uint16), stamp),
        '4d': (image[None], stamp),
        'nan_stamp': (image, math.nan),
        'inf_stamp': (image, math.inf),
        'text_stamp': (image, 'x'),
        'none_stamp': (image, None),
    }[kind]
    stabilizer = Stabilizer(configured(intention__window_after=3))
    with pytest.raises(ValueError):
        stabilizer.push(bad_image, bad_stamp)
    outputs = []
    for image, stamp in shaky_small_frames[:5]:
        outputs.extend(stabilizer.push(image, stamp))
    with pytest.raises(ValueError):
        stabilizer.push(bad_image, bad_stamp)
    outputs.extend(run_stabilizer(shaky_small_frames[5:15], stabilizer=stabilizer))
    assert [frame.index for frame in outputs] == list(range(15))
    assert [frame.stamp for frame in outputs] == [s for _, s in shaky_small_frames[:15]]
    assert stabilizer.segment_breaks == {}
    assert all(frame.estimate.status == 'ok' for frame in outputs[1:])
    assert not any(frame.freeze.frozen for frame in outputs)


def test_configure_new_freeze_limit_takes_effect(shaky_small_frames):
    """A tighter tx limit freezes the later frames whose |tx| exceeds it, and only those."""
    stabilizer = Stabilizer()
    outputs = []
    for image, stamp in shaky_small_frames[:40]:
        outputs.extend(stabilizer.push(image, stamp))
    width = shaky_small_frames[0][0].shape[1]
    limit_px = 1.0
    config = stabilizer.config.with_values({'freeze.max_tx_ratio': limit_px / width})
    assert stabilizer.configure(config) == []
    assert stabilizer.config == config
    for image, stamp in shaky_small_frames[40:]:
        outputs.extend(stabilizer.push(image, stamp))
    outputs.extend(stabilizer.flush())
    assert [frame.index for frame in outputs] == list(range(len(shaky_small_frames)))
    assert not any(frame.freeze.frozen for frame in outputs[:40])
    later = outputs[40:]
    for frame in later:
        assert frame.freeze.frozen == (abs(frame.inter_frame.tx) > limit_px)
        if frame.freeze.frozen:
            assert frame.freeze.reason == 'translation_x'
            assert frame.freeze.limit == pytest.approx(limit_px)
    assert 0 < sum(frame.freeze.frozen for frame in later) < len(later)


def test_configure_new_intention_window_flushes(shaky_small_frames):
    """Changing the window returns the held frames; the new delay applies from then on."""
    stabilizer = Stabilizer()
    outputs = []
    for image, stamp in shaky_small_frames[:20]:
        outputs.extend(stabilizer.push(image, stamp))
    assert [frame.index for frame in outputs] == list(range(9))
    flushed = stabilizer.configure(stabilizer.config.with_values({'intention.window_after': 3}))
    assert [frame.index for frame in flushed] == list(range(9, 20))
    for count, (image, stamp) in enumerate(shaky_small_frames[20:30]):
        pushed = stabilizer.push(image, stamp)
        assert [frame.index for frame in pushed] == ([] if count < 3 else [17 + count])
    assert [frame.index for frame in stabilizer.flush()] == [27, 28, 29]
    assert stabilizer.segment_breaks == {}


def test_configure_without_window_change_keeps_held_frames(shaky_small_frames):
    """Changing only the border or estimation keeps the held frames and the path."""
    stabilizer = Stabilizer()
    outputs = []
    for image, stamp in shaky_small_frames[:20]:
        outputs.extend(stabilizer.push(image, stamp))
    config = stabilizer.config.with_values({'compensation.border': 'black',
                                            'estimation.method': 'orb'})
    assert stabilizer.configure(config) == []
    for image, stamp in shaky_small_frames[20:40]:
        outputs.extend(stabilizer.push(image, stamp))
    outputs.extend(stabilizer.flush())
    assert [frame.index for frame in outputs] == list(range(40))
    assert all(frame.estimate.status == 'ok' for frame in outputs[1:])
    for previous, frame in zip(outputs, outputs[1:]):
        expected = previous.path.then(frame.inter_frame)
        assert frame.path.vector() == pytest.approx(expected.vector(), abs=1e-12)


def test_stage_seconds_cover_every_stage(shaky_small_frames):
    """After each push stage_seconds has every stage, non-negative, and measured work shows."""
    stabilizer = Stabilizer(configured(intention__window_after=2))
    assert set(stabilizer.stage_seconds) == set(STAGES)
    for count, (image, stamp) in enumerate(shaky_small_frames[:6]):
        outputs = stabilizer.push(image, stamp)
        seconds = stabilizer.stage_seconds
        assert set(seconds) == set(STAGES)
        assert all(isinstance(value, float) and value >= 0.0 for value in seconds.values())
        assert seconds['prepare'] > 0.0
        if count > 0:
            assert seconds['estimate'] > 0.0
        assert (seconds['filter'] > 0.0 and seconds['warp'] > 0.0) == bool(outputs)


def test_independent_segments_after_flush(shaky_small_frames, run_stabilizer):
    """After a flush the next push starts a new stream with its own first frame."""
    stabilizer = Stabilizer()
    first = run_stabilizer(shaky_small_frames[:12], stabilizer=stabilizer)
    second = run_stabilizer(shaky_small_frames[12:24], stabilizer=stabilizer)
    assert [frame.index for frame in first + second] == list(range(24))
    assert second[0].estimate.status == 'first_frame' and second[0].path == Motion()
    assert stabilizer.segment_breaks == {}


def test_small_images_are_stabilized(run_stabilizer):
    """A 64x48 mono stream works end to end."""
    sequence = ShakySequence(64, 48, 20, seed=9, channels=1)
    outputs = run_stabilizer(sequence)
    assert [frame.index for frame in outputs] == list(range(20))
    assert all(frame.image.shape == (48, 64) for frame in outputs)


def test_stage_seconds_count_frames_flushed_by_a_segment_break(shaky_small_frames):
    """The push that breaks a segment times the warp of the frames it flushes."""
    stabilizer = Stabilizer(configured(intention__window_after=4))
    for image, stamp in shaky_small_frames[:8]:
        stabilizer.push(image, stamp)
    image, stamp = shaky_small_frames[8]
    flushed = stabilizer.push(cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2)),
                              stamp)
    assert len(flushed) == 4
    assert stabilizer.stage_seconds['warp'] > 0.0 and stabilizer.stage_seconds['filter'] > 0.0


@pytest.mark.parametrize('window_after', [0, 3, 11])
def test_output_holds_still_through_a_freeze(window_after, run_stabilizer):
    """Within a freeze the output repeats too: each correction is the previous frame's."""
    sequence = ShakySequence(320, 240, 70, seed=9, bursts=[FreezeBurst(40, 20, Motion())])
    outputs = run_stabilizer(sequence, configured(intention__window_after=window_after))
    repeated = [frame for frame in outputs if frame.freeze.reason == 'repeated_frame']
    assert len(repeated) == 20
    # Without a future frame, the first repeat cannot tell a freeze from a lone repeat.
    for frame in repeated[1:] if window_after == 0 else repeated:
        previous = outputs[frame.index - 1]
        assert frame.correction == previous.correction, frame.index
        np.testing.assert_array_equal(frame.warp, previous.warp)

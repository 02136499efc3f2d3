"""The objective metrics and ``stabilizer_evaluate``: hand cases, generated sequences, bags."""

import json
import math

import cv2
import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from rosbags.typesys import get_typestore, Stores

from stabilizer_ros.core import image_center, IntentionConfig, Motion
from stabilizer_ros.core.intention import intention_at
from stabilizer_ros.evaluation import evaluate
from stabilizer_ros.evaluation import paper_metrics, standard_metrics, tracking

ROS2 = get_typestore(Stores.ROS2_JAZZY)
WIDTH, HEIGHT = 320, 240
CENTER = image_center(WIDTH, HEIGHT)


def texture(width=WIDTH, height=HEIGHT, seed=5):
    """Return a smooth random BGR texture with corners at several scales."""
    rng = np.random.default_rng(seed)
    image = np.zeros((height, width, 3), np.float32)
    for cell, weight in ((4, 80.0), (16, 90.0), (48, 90.0)):
        small = rng.random((height // cell + 2, width // cell + 2, 3)).astype(np.float32)
        image += weight * cv2.resize(small, (width, height), interpolation=cv2.INTER_CUBIC)
    return np.clip(image, 0, 255).astype(np.uint8)


def warped(image, matrix):
    """Warp an image by a 3x3 output_from_input pixel matrix, reflecting at the borders."""
    return cv2.warpAffine(image, matrix[:2], image.shape[1::-1], flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REFLECT)


def about_center(linear):
    """Return the 3x3 matrix of a 2x2 linear map taken about the image centre."""
    c = np.array(CENTER)
    matrix = np.eye(3)
    matrix[:2, :2] = linear
    matrix[:2, 2] = c - np.asarray(linear) @ c
    return matrix


def test_parameter_rmse_hand_case():
    """Each parameter's RMSE is taken on its own, over the frames that count."""
    reference = [Motion(), Motion(), Motion()]
    estimated = [Motion(1.01, 0.0, 3.0, 0.0), Motion(0.99, 0.02, -3.0, 4.0),
                 Motion(1.0, 0.0, 100.0, 0.0)]
    errors = paper_metrics.parameter_rmse(estimated, reference, frames=[0, 1])
    assert errors == pytest.approx({'scale': 0.01, 'theta': math.sqrt(0.0002), 'tx': 3.0,
                                    'ty': math.sqrt(8.0)})
    assert paper_metrics.parameter_rmse(reference, reference) == dict.fromkeys(
        paper_metrics.PARAMETERS, 0.0)
    with pytest.raises(ValueError):
        paper_metrics.parameter_rmse(estimated, reference[:2])


def test_parameter_rmse_of_the_estimates_on_a_generated_sequence(shaky_small, shaky_small_run):
    """Eq. 8: the default estimator is within a tenth of a pixel of the generated truth."""
    kept = [frame.index for frame in shaky_small_run if frame.index > 0
            and not frame.freeze.frozen]
    assert len(kept) == len(shaky_small) - 1
    errors = paper_metrics.parameter_rmse([frame.inter_frame for frame in shaky_small_run],
                                          shaky_small.true_inter_frame, kept)
    assert errors['tx'] < 0.1 and errors['ty'] < 0.1
    assert errors['theta'] < 5e-4 and errors['scale'] < 5e-4
    assert errors['tx'] == pytest.approx(paper_metrics.rmse(
        [shaky_small_run[i].inter_frame.tx for i in kept],
        [shaky_small.true_inter_frame[i].tx for i in kept]))


def test_all_samples_intention_is_the_core_filter_with_a_whole_window():
    """The closed form equals intention_at with a window covering every frame."""
    rng = np.random.default_rng(3)
    count = 60
    values = np.cumsum(rng.normal(0.0, [0.002, 0.003, 2.0, 1.5], (count, 4)), axis=0)
    path = [Motion.from_vector(row) for row in values]
    ideal = paper_metrics.all_samples_intention(path)
    config = IntentionConfig(window_before=count, window_after=count)
    for index in range(count):
        assert ideal[index].vector() == pytest.approx(intention_at(values, index, config),
                                                      abs=1e-9)


def test_all_samples_intention_keeps_a_line_and_a_single_frame():
    """A steady pan is its own intention, and one frame is left as it is."""
    line = [Motion(1.001 ** k, 0.002 * k, 1.5 * k - 4.0, -0.5 * k) for k in range(25)]
    for ideal, motion in zip(paper_metrics.all_samples_intention(line), line):
        assert ideal.vector() == pytest.approx(motion.vector(), abs=1e-9)
    assert paper_metrics.all_samples_intention([Motion(tx=3.0)]) == [Motion(tx=3.0)]
    assert paper_metrics.all_samples_intention([]) == []


@pytest.mark.parametrize('matrix, scale, distortion', [
    (np.eye(3), 1.0, 1.0),
    (Motion(1.25, 0.3, 7.0, -2.0).matrix(CENTER), 1.25, 1.0),
    (about_center(np.array([[0.0, -0.8], [1.2, 0.0]])), math.sqrt(0.96), 0.8 / 1.2),
    (2.0 * Motion(0.8).matrix(CENTER), 0.8, 1.0),
    (Motion(0.9).matrix(CENTER)[:2], 0.9, 1.0),
])
def test_scale_and_distortion_hand_cases(matrix, scale, distortion):
    """Scale is sqrt|det A| and distortion the singular value ratio, whatever the rotation."""
    assert standard_metrics.scale_and_distortion(matrix) == pytest.approx((scale, distortion))


def test_fit_homography_of_identical_frames_is_the_identity():
    """Identical frames fit the identity; a featureless frame fits nothing."""
    image = texture()
    assert tracking.fit_homography(image, image.copy()) == pytest.approx(np.eye(3), abs=1e-6)
    flat = np.full((HEIGHT, WIDTH), 90, np.uint8)
    assert tracking.fit_homography(flat, flat) is None
    with pytest.raises(ValueError):
        tracking.fit_homography(image, image[:-2])


@pytest.mark.parametrize('matrix', [
    Motion(tx=5.0, ty=-3.0).matrix(CENTER),
    Motion(1.1, 0.05).matrix(CENTER),
    Motion(1 / 1.1, -0.03, 2.0, 1.0).matrix(CENTER),
    about_center(np.diag([1.1, 0.9])),
], ids=['shift', 'zoom-in-roll', 'zoom-out-roll-shift', 'anisotropic'])
def test_fit_homography_recovers_a_known_warp(matrix):
    """A known warp is recovered to a few hundredths of a pixel, and so its scale."""
    image = texture()
    fitted = tracking.fit_homography(image, warped(image, matrix))
    corners = np.array([[0, 0, 1], [WIDTH - 1, 0, 1], [0, HEIGHT - 1, 1],
                        [WIDTH - 1, HEIGHT - 1, 1]], np.float64).T
    mapped = fitted @ corners
    assert mapped[:2] / mapped[2] == pytest.approx((matrix @ corners)[:2], abs=0.3)
    assert standard_metrics.scale_and_distortion(fitted) == pytest.approx(
        standard_metrics.scale_and_distortion(matrix), abs=2e-3)


def test_cropping_meter_on_known_warps():
    """Cropping is 1/scale clipped to 1 per pair, averaged; distortion is the worst pair's."""
    image = texture()
    meter = standard_metrics.CroppingMeter()
    assert math.isnan(meter.cropping_ratio) and math.isnan(meter.distortion)
    meter.add(image, image)
    meter.add(image, warped(image, Motion(1.25).matrix(CENTER)))
    meter.add(image, warped(image, Motion(0.8).matrix(CENTER)))
    meter.add(image, warped(image, about_center(np.diag([1.1, 0.9]))))
    flat = np.zeros_like(image)
    meter.add(flat, flat)
    assert meter.pairs == 4 and meter.failed == 1
    # 1/1, 1/1.25, 1/0.8 clipped to 1, 1/sqrt(1.1 * 0.9) clipped to 1
    assert meter.cropping_ratio == pytest.approx((1.0 + 0.8 + 1.0 + 1.0) / 4, abs=2e-3)
    assert meter.distortion == pytest.approx(0.9 / 1.1, abs=2e-3)


def sinusoid(count, cycles, amplitude=1.0):
    """Return amplitude * sin(2 pi cycles k / count) for k = 0 .. count - 1."""
    return amplitude * np.sin(2 * math.pi * cycles * np.arange(count) / count)


@pytest.mark.parametrize('cycles, expected', [(1, 1.0), (3, 1.0), (5, 1.0), (6, 0.0),
                                              (20, 0.0), (49, 0.0)])
def test_low_frequency_ratio_of_a_pure_sinusoid(cycles, expected):
    """A sinusoid of 1 to 5 whole cycles is all low band (components 2-6); above, none."""
    assert standard_metrics.low_frequency_ratio(sinusoid(100, cycles, 7.0) + 3.0) == pytest.approx(
        expected, abs=1e-9)


def test_low_frequency_ratio_of_a_mixture_and_edge_cases():
    """Energies add: amplitudes 1 and 0.5 give 1 / 1.25; still and short series are special."""
    mixture = sinusoid(90, 2) + sinusoid(90, 17, 0.5)
    assert standard_metrics.low_frequency_ratio(mixture) == pytest.approx(0.8)
    assert standard_metrics.low_frequency_ratio(np.full(50, 4.0)) == 1.0
    assert standard_metrics.low_frequency_ratio((-1.0) ** np.arange(50)) == 0.0
    assert math.isnan(standard_metrics.low_frequency_ratio(np.arange(12.0)))
    assert not math.isnan(standard_metrics.low_frequency_ratio(np.arange(13.0)))
    assert standard_metrics.low_frequency_ratio(sinusoid(60, 8), components=8) == \
        pytest.approx(1.0)


def steps_of(path):
    """Return the cur_from_prev homographies of a path of cur_from_first motions."""
    matrices = [motion.matrix(CENTER) for motion in path]
    return [later @ np.linalg.inv(earlier) for earlier, later in zip(matrices, matrices[1:])]


def test_stability_scores_of_a_known_path():
    """Translation is the smaller of x and y; a roll about the centre is no translation."""
    count = 120
    tx = sinusoid(count, 2, 10.0)
    ty = sinusoid(count, 3, 3.0) + sinusoid(count, 17, 1.0)
    theta = sinusoid(count, 4, 0.02) + sinusoid(count, 30, 0.01)
    path = [Motion(1.0, a, x, y) for a, x, y in zip(theta, tx, ty)]
    translation, rotation = standard_metrics.stability_scores(steps_of(path), CENTER)
    assert translation == pytest.approx(0.9, abs=1e-6)
    assert rotation == pytest.approx(0.8, abs=1e-6)
    roll_only = [Motion(theta=a) for a in theta]
    scores = standard_metrics.stability_scores(steps_of(roll_only), CENTER)
    assert scores == pytest.approx((1.0, 0.8), abs=1e-6)


def shifted_frames(tx, ty):
    """Return frames of a texture shifted by each (tx, ty) pixels."""
    image = texture(WIDTH + 80, HEIGHT + 80)
    return [cv2.warpAffine(image, np.array([[1.0, 0.0, x - 40.0], [0.0, 1.0, y - 40.0]]),
                           (WIDTH, HEIGHT), flags=cv2.INTER_LINEAR) for x, y in zip(tx, ty)]


def test_stability_meter_on_frames_with_a_known_path():
    """Frames following a slow sinusoid score near 1, fast shake near 0."""
    count = 40
    slow = standard_metrics.StabilityMeter()
    for frame in shifted_frames(sinusoid(count, 2, 12.0), sinusoid(count, 1, 6.0)):
        slow.add(frame)
    assert slow.frames == count and slow.failed == 0
    assert slow.value[0] == pytest.approx(1.0, abs=0.01)
    fast = standard_metrics.StabilityMeter()
    for frame in shifted_frames(sinusoid(count, 15, 4.0), sinusoid(count, 11, 4.0)):
        fast.add(frame)
    assert fast.value[0] < 0.02
    assert all(math.isnan(value) for value in standard_metrics.StabilityMeter().value)


@pytest.mark.slow
def test_objective_metrics_on_a_generated_sequence(shaky_small_frames, shaky_small_run):
    """Stabilizing raises stability; crop_zoom's 1.1 zoom shows as cropping 1/1.1, no shear."""
    original = [image for image, _ in shaky_small_frames]
    stabilized = [frame.image for frame in shaky_small_run]
    results, counts = evaluate.evaluate(enumerate(original), enumerate(stabilized))
    before, after = results['original'], results['stabilized']
    assert set(before) == {'itf', 'itf_central', 'stability_translation', 'stability_rotation'}
    assert set(after) == set(before) | {'cropping_ratio', 'distortion'}
    assert counts['pairs'] == len(original) and counts['failed_pairs'] == 0
    assert after['itf'] > before['itf'] + 5.0
    assert after['itf_central'] == pytest.approx(paper_metrics.itf(stabilized, 0.8))
    assert after['stability_translation'] > before['stability_translation']
    assert after['stability_rotation'] > before['stability_rotation']
    expected = np.mean([min(1.0, 1.0 / (1.1 * frame.correction.scale))
                        for frame in shaky_small_run])
    assert after['cropping_ratio'] == pytest.approx(expected, abs=2e-3)
    assert 0.98 < after['distortion'] <= 1.0


def write_video(path, frames):
    """Write frames losslessly (FFV1), or skip when this OpenCV cannot."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*'FFV1'), 30.0, (width, height))
    if not writer.isOpened():
        pytest.skip('this OpenCV build cannot write FFV1')
    for frame in frames:
        writer.write(frame)
    writer.release()


@pytest.fixture(scope='module')
def small_pair(shaky_small_frames, shaky_small_run):
    """Return 40 original and stabilized frames, halved to 160x120, with their stamps."""
    def half(image):
        return cv2.resize(image, (WIDTH // 2, HEIGHT // 2), interpolation=cv2.INTER_AREA)

    original = [half(image) for image, _ in shaky_small_frames[:40]]
    stabilized = [half(frame.image) for frame in shaky_small_run[:40]]
    stamps = [stamp for _, stamp in shaky_small_frames[:40]]
    return original, stabilized, stamps


@pytest.mark.slow
def test_evaluate_tool_on_videos_writes_the_json(small_pair, tmp_path, capsys):
    """The tool prints the table and writes exactly the documented JSON keys."""
    original, stabilized, _ = small_pair
    write_video(tmp_path / 'in.mkv', original)
    write_video(tmp_path / 'out.mkv', stabilized)
    out_json = tmp_path / 'metrics.json'
    assert evaluate.main([str(tmp_path / 'in.mkv'), str(tmp_path / 'out.mkv'),
                          '--region', '0.7', '--json', str(out_json)]) == 0
    printed = capsys.readouterr().out
    assert 'ITF, central 70% (dB)' in printed and 'cropping ratio' in printed
    written = json.loads(out_json.read_text())
    expected, _ = evaluate.evaluate(enumerate(original), enumerate(stabilized), 0.7)
    assert written.keys() == expected.keys()
    for name in ('original', 'stabilized'):
        assert written[name] == pytest.approx(expected[name])
    assert 0.0 <= written['stabilized']['cropping_ratio'] <= 1.0
    assert 0.0 <= written['stabilized']['distortion'] <= 1.0


def image_message(image, stamp):
    """Return a bgr8 sensor_msgs/Image of the typestore, stamped."""
    classes = ROS2.types
    seconds = int(stamp)
    header = classes['std_msgs/msg/Header'](
        stamp=classes['builtin_interfaces/msg/Time'](sec=seconds,
                                                     nanosec=round((stamp - seconds) * 1e9)),
        frame_id='camera')
    return classes['sensor_msgs/msg/Image'](
        header=header, height=image.shape[0], width=image.shape[1], encoding='bgr8',
        is_bigendian=0, step=image.shape[1] * 3, data=image.reshape(-1).copy())


def compressed_message(image, stamp):
    """Return a PNG (lossless) sensor_msgs/CompressedImage of the typestore, stamped."""
    classes = ROS2.types
    header = image_message(image[:1, :1], stamp).header
    return classes['sensor_msgs/msg/CompressedImage'](
        header=header, format='png', data=np.frombuffer(cv2.imencode('.png', image)[1],
                                                        np.uint8).copy())


@pytest.mark.slow
def test_evaluate_tool_on_a_bag_pairs_by_stamp(small_pair, tmp_path, capsys):
    """Two bag topics are paired by header stamp, so a lost message shifts no later pair."""
    original, stabilized, stamps = small_pair
    bag = tmp_path / 'run'
    lost = 7
    with Writer(bag, version=9) as writer:
        raw = writer.add_connection('/camera/image_raw', 'sensor_msgs/msg/Image', typestore=ROS2)
        out = writer.add_connection('/camera/stabilized/image_raw/compressed',
                                    'sensor_msgs/msg/CompressedImage', typestore=ROS2)
        for index, (image, result, stamp) in enumerate(zip(original, stabilized, stamps)):
            time_ns = 10 ** 9 + round(stamp * 1e9)
            writer.write(raw, time_ns, ROS2.serialize_cdr(image_message(image, stamp),
                                                          'sensor_msgs/msg/Image'))
            if index != lost:
                writer.write(out, time_ns + 1000, ROS2.serialize_cdr(
                    compressed_message(result, stamp), 'sensor_msgs/msg/CompressedImage'))
    out_json = tmp_path / 'bag.json'
    assert evaluate.main([f'{bag}:/camera/image_raw',
                          f'{bag}:camera/stabilized/image_raw/compressed',
                          '--json', str(out_json)]) == 0
    printed = capsys.readouterr().out
    assert 'pairs by stamp' in printed and f'pairs {len(original) - 1} (fit failed 0)' in printed
    kept = [image for index, image in enumerate(stabilized) if index != lost]
    cropping, stability = standard_metrics.CroppingMeter(), standard_metrics.StabilityMeter()
    for index, image in enumerate(stabilized):
        if index != lost:
            cropping.add(original[index], image)
            stability.add(image)
    written = json.loads(out_json.read_text())
    assert written['stabilized'] == pytest.approx({
        'itf': paper_metrics.itf(kept), 'itf_central': paper_metrics.itf(kept, 0.8),
        'stability_translation': stability.value[0], 'stability_rotation': stability.value[1],
        'cropping_ratio': cropping.cropping_ratio, 'distortion': cropping.distortion})
    expected, _ = evaluate.evaluate(enumerate(original), enumerate(stabilized))
    assert written['original'] == pytest.approx(expected['original'])


def test_parse_source_and_its_errors(tmp_path, capsys):
    """Videos, BAG:TOPIC and mistakes are told apart, and a mistake exits 1 with a reason."""
    video = tmp_path / 'clip.mp4'
    video.write_bytes(b'')
    bag_dir = tmp_path / 'bag'
    bag_dir.mkdir()
    assert evaluate.parse_source(str(video)) == (video, None)
    assert evaluate.parse_source(f'{bag_dir}:/cam/image:raw') == (bag_dir, '/cam/image:raw')
    for wrong in (str(bag_dir), str(tmp_path / 'missing.mp4'), f'{bag_dir}:'):
        with pytest.raises(evaluate.EvaluationError):
            evaluate.parse_source(wrong)
    assert evaluate.main([str(tmp_path / 'missing.mp4'), str(video)]) == 1
    assert 'no such file' in capsys.readouterr().err

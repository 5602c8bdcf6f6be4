"""Whether the estimate can be trusted now: the level and the reasons /diagnostics reports.

ROS-free: the node maps the level onto DiagnosticStatus (0 OK, 1 WARN, 2 ERROR); the offline
command line prints the same reasons at the end of a run.
"""
from __future__ import annotations

import math

from imu_position.calibration.field_check import MIN_COVERAGE
from imu_position.fusion.attitude import FIELD_NONE, FIELD_OK, FIELD_UNACCEPTED, field_rules
from imu_position.fusion.kernel.step import RESTS_AT_SPEED_TO_SAY

OK, WARN, ERROR = 0, 1, 2

# What fits when a profile that needs rests finds none (the same hints as the core's log line).
NO_REST_HINTS = {
    '': 'motion_profile oscillating (motion about a point) or free fits',
    'free': 'position is dead reckoning between rests',
    'rail': 'a linear unit should rest between moves',
    'foot': 'no stance seen: is the sensor on a foot?',
}


# Bias learning needs two agreeing windows of bias_rest_time (kernel/rest_bias.py): say that it
# has not happened once this many of them have passed since the alignment.
BIAS_UNLEARNT_AFTER = 4
UNLEARNT_BIAS_PREFIX = 'the gyro bias is not learnt'
UNACCEPTED_FIELD_PREFIX = "the magnetometer's field is not accepted yet"


def unlearnt_bias_reason(params: dict, rests_unconfirmed: int, beyond_count: int = 0,
                         beyond_largest: float = 0.0, across_gravity: int = 0,
                         quietest_accel: float = 0.0, quietest_gyro: float = 0.0) -> str:
    """What to tell a user whose run has not learnt the gyro bias (the node and the CLI);
    beyond_*: the still spells refused as beyond gyro_bias_limit, and their largest axis
    (rad/s); across_gravity: those whose part across gravity was learnt (the VQF engine);
    quietest_*: the stillest the accelerometer (m/s²) and gyro (rad/s) read, when beyond
    their bias_rest_*_threshold (a sensor too noisy for it: holding still cannot help)."""
    if beyond_count:
        learnt = (' about the vertical (its part across gravity, which gravity showed still, '
                  f'is learnt from {across_gravity} of them)' if across_gravity else '')
        return (f'{UNLEARNT_BIAS_PREFIX}{learnt}: {beyond_count} still spell(s) read a steady '
                f'{math.degrees(beyond_largest):.1f} deg/s, beyond gyro_bias_limit '
                f'({math.degrees(params["gyro_bias_limit"]):.1f} deg/s). A slow turn about the '
                f'vertical reads so; if the sensor was still, its gyro is that far off: '
                f'calibrate it (docs/calibration.md) or raise gyro_bias_limit')
    still = 2.0 * params['bias_rest_time']
    noisy = []
    if quietest_accel:
        noisy.append(f'the accelerometer read {quietest_accel:.2f} m/s^2 rms off its low-pass, '
                     f'beyond bias_rest_accel_threshold ({params["bias_rest_accel_threshold"]:g})')
    if quietest_gyro:
        noisy.append(f'the gyro {math.degrees(quietest_gyro):.1f} deg/s rms, beyond '
                     f'bias_rest_gyro_threshold '
                     f'({math.degrees(params["bias_rest_gyro_threshold"]):.1f} deg/s)')
    if noisy:
        return (f'{UNLEARNT_BIAS_PREFIX}: no still spell of {still:g} s yet, and none can '
                f'pass: at its stillest {" and ".join(noisy)} (the noise per sample of this '
                f'sensor, at this rate). Raise the threshold above that for this sensor')
    kept = (f'; {rests_unconfirmed} kept back, none confirmed by a second'
            if rests_unconfirmed else '')
    return (f'{UNLEARNT_BIAS_PREFIX}: no still spell of {still:g} s yet{kept}. The heading '
            f'drifts with the bias (an x-IMU\'s reaches 0.5 deg/s); hold the sensor still for '
            f'{still:g} s')


def unlearnt_bias_reason_from_stats(params: dict, stats: dict) -> str:
    """unlearnt_bias_reason with what a pipeline's stats say (PositionPipeline.stats)."""
    return unlearnt_bias_reason(params, int(stats.get('rests_unconfirmed', 0)),
                                int(stats.get('rests_beyond_limit', 0)),
                                float(stats.get('rest_gyro_beyond_limit_rad_s', 0.0)),
                                int(stats.get('rests_across_gravity', 0)),
                                float(stats.get('rest_accel_quietest_m_s2', 0.0)),
                                float(stats.get('rest_gyro_quietest_rad_s', 0.0)))


# the pipeline's counters of samples it did not use, and what each means (a rejected_* counter
# not listed here is still counted, under its own name: no kind is left out of a total)
SAMPLE_REJECTIONS = {'rejected_nonfinite': 'not finite',
                     'rejected_out_of_range': 'beyond the sensor range'}
NOT_A_SAMPLE = ('rejected_mag_nonfinite',)      # a magnetometer reading; its sample was used


def rejected_samples(stats: dict) -> dict:
    """{what: count} of the samples the pipeline rejected, every kind (stats: its .stats)."""
    out = {}
    for key, value in stats.items():
        if key.startswith('rejected_') and key not in NOT_A_SAMPLE and value:
            out[SAMPLE_REJECTIONS.get(key, key)] = int(value)
    return out


def rejection_summary(stats: dict) -> str:
    """'rejected 12 (10 not finite, 2 beyond the sensor range)', or 'rejected 0'."""
    kinds = rejected_samples(stats)
    total = sum(kinds.values())
    if not kinds:
        return 'rejected 0'
    return f'rejected {total} (' + ', '.join(f'{n} {what}' for what, n in kinds.items()) + ')'


def assess(pipeline) -> tuple[int, list[str]]:
    """(level, reasons) for a PositionPipeline's state now."""
    p = pipeline.params
    level, reasons = OK, []

    def say(lvl: int, text: str) -> None:
        nonlocal level
        level = max(level, lvl)
        reasons.append(text)

    if not pipeline.aligned:
        say(WARN, 'aligning: no estimate yet')
        return level, reasons
    position = pipeline.position
    if not all(math.isfinite(v) for v in position):
        say(ERROR, 'the position is not finite: call ~/reset')
        return level, reasons
    limit = p['max_plausible_distance']
    distance = math.sqrt(sum(v * v for v in position))
    if limit > 0.0 and distance > limit:
        say(ERROR, f'the position is {distance:.0f} m from the start, beyond '
                   f'max_plausible_distance ({limit:g} m): it is not usable; call ~/reset')
    relies_on_rests = p['motion_model'] != 'highpass' and p['max_time_without_rest'] > 0.0
    without = pipeline.time_without_rest
    if relies_on_rests and without > p['max_time_without_rest']:
        hint = NO_REST_HINTS.get(p['motion_profile'], 'position is dead reckoning')
        say(WARN, f'no rest for {without:.0f} s: position is dead reckoning; {hint}')
    if not pipeline.velocity_known and p['motion_model'] != 'highpass':
        say(WARN, 'started in motion: the velocity was taken as zero until the first stop')
    if pipeline.rests_at_speed >= RESTS_AT_SPEED_TO_SAY:
        say(WARN, f'{pipeline.rests_at_speed} rests began at speed with no deceleration: a '
                  'constant-speed cruise reads like a rest; for a linear unit or gantry use '
                  'motion_profile rail')
    noise, threshold = pipeline.accel_noise
    if noise:
        say(WARN, f'the accelerometer at rest is noisier ({noise:.2f} m/s² rms) than '
                  f'stationary_acc_threshold ({p["stationary_acc_threshold"]:g}) allows: rests '
                  f'may be missed (noise alone takes a window mean to {threshold:.2f}); raise '
                  'it a little above that for this sensor')
    if pipeline.walks_seen:
        say(WARN, 'the motion looks like a foot-mounted walk (strides: fast turns between '
                  'short stances, at a steady cadence); the defaults miss a rolling stance '
                  'or one the tilt error hides: on a foot use motion_profile foot')
    if pipeline.cruises_timed_out:
        say(WARN, f'{pipeline.cruises_timed_out} rests were declared by stationary_timeout '
                  f'({p["stationary_timeout"]:g} s) while the speed test read the motion\'s '
                  'speed: a cruise longer than that lost its velocity; raise '
                  'stationary_timeout above the longest move')
    if p['gyro_bias_estimation'] and not pipeline.gyro_bias_learnt and \
            pipeline.time_aligned > BIAS_UNLEARNT_AFTER * p['bias_rest_time']:
        say(WARN, unlearnt_bias_reason_from_stats(p, pipeline.stats))
    offset = pipeline.field_offset_reason
    if offset is not None:
        say(WARN, offset)
    if p['use_magnetometer']:
        state = pipeline.magnetometer_state
        if state is None:                      # the kernel's filters
            if not pipeline.magnetometer_usable:
                say(WARN, 'the magnetometer is not used (field implausible or disturbed): the '
                          'heading follows the gyro')
        elif state != FIELD_OK:
            say(WARN, magnetometer_reason(state, field_rules(p['vqf_tau_mag'])))
    return level, reasons


def magnetometer_reason(state: str, rules: dict) -> str:
    """What the VQF engine's magnetometer state (fusion.attitude FIELD_*) means for the
    heading, with the VQF settings that make it so (rules: fusion.attitude.field_rules); the
    node's /diagnostics and `imu-position process` say it."""
    if state == FIELD_NONE:
        return ('the magnetometer gave no plausible reading (an Earth field is 15-100 uT: '
                'saturated, not calibrated, or none in the data): the heading follows the gyro')
    if state == FIELD_UNACCEPTED:
        return (f'{UNACCEPTED_FIELD_PREFIX}: VQF takes a field once its '
                f'norm and dip hold for {rules["magNewFirstTime"]:g} s while the sensor turns '
                f'faster than {rules["magNewMinGyr"]:g} deg/s (held still, a field that moves '
                f'with the sensor would read as steady). Until then the heading follows it at '
                f'half rate (time constant {rules["magRejectionFactor"] * rules["tauMag"]:g} '
                f's), lagging by that time times the gyro\'s bias about the vertical; turn the '
                f'sensor to have it accepted')
    return (f'the magnetometer reads a disturbed field (its norm or dip is off the accepted '
            f'field\'s: iron or a magnet nearby): the heading follows the gyro for up to '
            f'{rules["magMaxRejectionTime"]:g} s, then the field at half rate (time constant '
            f'{rules["magRejectionFactor"] * rules["tauMag"]:g} s), until the field is back or a '
            f'new one is accepted')


def field_check_summary(stats: dict) -> str:
    """What the live hard-iron check (calibration/field_check.py) could see over a run (a
    pipeline's stats, use_magnetometer), for the end of `imu-position process`: a run that
    never turned enough for a fit cannot say whether the magnetometer is calibrated."""
    seen = stats.get('mag_directions_seen_pct', 0)
    if stats.get('mag_sphere_fits', 0):
        return (f'the magnetometer\'s calibration was checked on its readings '
                f'({stats["mag_sphere_fits"]} sound sphere fits)')
    return (f'the magnetometer\'s calibration could not be checked: its readings covered {seen} '
            f'% of the field\'s directions, {100 * MIN_COVERAGE:.0f} % needed (a sensor that '
            f'turns about one axis only, a vehicle, never shows a hard iron this way: calibrate '
            f'it with the calibrator node, docs/calibration.md)')


def field_summary(stats: dict, params: dict) -> str:
    """The VQF engine's magnetometer over a whole run (a pipeline's stats), for the end of
    `imu-position process`: when the field was accepted and how much of it was disturbed, or
    the warning that it never was."""
    rules = field_rules(params['vqf_tau_mag'])
    if 'field_accepted_s' not in stats:
        state = FIELD_UNACCEPTED if stats.get('mag_readings_fed', 0) else FIELD_NONE
        return 'warning: ' + magnetometer_reason(state, rules)
    since = stats.get('mag_readings_since_accepted', 0)
    bad = stats.get('mag_readings_disturbed', 0)
    share = 100.0 * bad / since if since else 0.0
    return (f'the magnetometer\'s field was accepted at {stats["field_accepted_s"]:.1f} s '
            f'(before that the heading followed it at half rate); {bad} of the {since} readings '
            f'since ({share:.0f} %) read disturbed')

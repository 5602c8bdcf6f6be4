"""imu_position.timing.StampJumps: lost samples against jumps of the clock (ROS-free)."""
from imu_position.timing import StampJumps

P = 1_953_125                 # 512 Hz in ns
LIMIT = 5_000_000_000         # 5 s
T0 = 1_700_000_000 * 1_000_000_000


def feed(stamps, limit=LIMIT):
    """Run the stamps through StampJumps as the estimator node does; (missed, jumps)."""
    jumps = StampJumps()
    missed = 0
    for last, stamp in zip(stamps, stamps[1:]):
        m = jumps.missed(last, stamp, P, limit)
        missed += 0 if m is None else m
    return missed, jumps.jumps


def test_a_regular_stream_misses_nothing():
    assert feed([T0 + i * P for i in range(1000)]) == (0, 0)


def test_a_gap_below_the_limit_counts_the_samples_missed():
    stamps = [T0 + i * P for i in range(100)] + [T0 + (100 + 40 + i) * P for i in range(100)]
    assert feed(stamps) == (40, 0)


def test_one_stamp_far_ahead_is_one_jump_and_no_loss():
    stamps = [T0 + i * P for i in range(200)]
    stamps[100] += 1_000_000 * 1_000_000_000          # +1e6 s on one message
    assert feed(stamps) == (0, 1)


def test_one_stamp_at_1970_is_one_jump_and_no_loss():
    stamps = [T0 + i * P for i in range(200)]
    stamps[100] = 1_000_000_000                        # 1970-01-01T00:00:01
    assert feed(stamps) == (0, 1)


def test_an_excursion_of_several_samples_is_one_jump_and_no_loss():
    stamps = [T0 + i * P for i in range(200)]
    for i in range(100, 105):
        stamps[i] += 3600 * 1_000_000_000              # five samples an hour ahead
    assert feed(stamps) == (0, 1)


def test_samples_lost_across_an_excursion_are_still_counted():
    stamps = [T0 + i * P for i in range(100)] + [T0 + 10**15] \
        + [T0 + (100 + 1 + 7 + i) * P for i in range(50)]   # 7 lost after the glitch
    assert feed(stamps) == (7, 1)


def test_a_jump_that_stays_is_a_new_time_base_and_the_next_one_counts_again():
    first = [T0 + i * P for i in range(100)]
    second = [T0 + 60 * 10**9 + i * P for i in range(5000)]     # +60 s, then stays (~10 s)
    back = [T0 + 10**9 + i * P for i in range(10)]              # a later jump back
    assert feed(first + second + back) == (0, 2)


def test_the_limit_decides_between_a_gap_and_a_jump():
    stamps = [T0 + i * P for i in range(100)] + [T0 + 3 * 10**9 + i * P for i in range(100)]
    missed, jumps = feed(stamps)                        # 3 s ahead, limit 5 s: a gap
    assert jumps == 0 and missed == round(3e9 / P) - 99 - 1     # step of 3 s - 99 periods
    assert feed(stamps, limit=2 * 10**9) == (0, 1)      # limit 2 s: a jump


def test_reset_forgets_an_open_excursion():
    jumps = StampJumps()
    assert jumps.missed(T0, T0 + 10**15, P, LIMIT) is None
    jumps.reset()
    assert jumps.missed(T0 + 10**15, T0 + P, P, LIMIT) is None    # a new jump, not a return
    assert jumps.jumps == 2


def test_without_a_known_period_nothing_is_counted_missing():
    jumps = StampJumps()
    assert jumps.missed(T0, T0 + 10 * P, 0, LIMIT) == 0


def test_stamp_gate_follows_a_rate_change_and_still_counts_losses():
    """Issue 22 item 12, ROS-free: 512 Hz, then 256 Hz (no misses, one rate change), then a
    loss of 3 (counted), back to 512 Hz (the minimum follows at once), then single losses
    (counted: fewer than RATE_CHANGE_STEPS equal steps in a row)."""
    from imu_position.estimator.stream import RATE_CHANGE_STEPS, StampGate
    gate, t, p = StampGate(), 0, 1_953_125
    def run(steps, count):
        nonlocal t
        for _ in range(count):
            t += steps * p
            assert not gate.stale(t, 0.5, 5.0)
    run(1, 1024)
    run(2, 1024)
    assert (gate.missed, gate.rate_changes, gate.period_ns) == (0, 1, 2 * p)
    run(8, 1)
    run(2, 20)
    assert gate.missed == 3
    run(1, 100)
    assert gate.missed == 3 and gate.period_ns == p
    for _ in range(RATE_CHANGE_STEPS - 1):
        run(2, 1)
        run(1, 1)
    assert gate.missed == 3 + RATE_CHANGE_STEPS - 1 and gate.rate_changes == 1


def test_stamp_ns_refuses_what_is_no_time():
    from imu_position.timing import stamp_ns
    assert stamp_ns(1, 999_999_999) == 1_999_999_999 and stamp_ns(0, 0) == 0
    assert stamp_ns(1, 1_000_000_000) is None and stamp_ns(5, 2 ** 32 - 1) is None
    assert stamp_ns(-1, 0) is None

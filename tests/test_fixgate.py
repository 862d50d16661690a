"""``onboard.fixgate``: a jumping landmark is refused, a fresh track is held only once its first
fixes agree, stale and reordered fixes never replace newer ones. Distances are worked by hand from
the gate rule ``|fix - (last - v dt)| <= jump_m + speed_m_s dt``."""
from __future__ import annotations

from lpmav.onboard.fixgate import JUMP, OUT_OF_ORDER, FixGate, GateOptions

DT = 0.05  # 20 Hz fixes


def _held_gate(fix: tuple[float, float] = (1.0, 0.0), options: GateOptions = GateOptions(),
               landmark: int = 0) -> tuple[FixGate, float]:
    """A gate holding ``fix`` for ``landmark`` after ``confirm`` agreeing fixes; returns the
    gate and the time of the last of them."""
    gate = FixGate(options)
    t = 0.0
    for k in range(options.confirm):
        t = k * DT
        assert gate.offer(landmark, fix, received=t, measured=t) is None
    assert gate.held()[landmark][0] == fix
    return gate, t


def test_a_landmark_that_jumps_is_refused_and_the_last_good_fix_kept() -> None:
    gate, t = _held_gate((1.0, 0.0))
    # 0.5 m + 2 m/s * 0.05 s = 0.6 m allowed; a reflection 3 m off is not the vehicle moving
    assert gate.offer(0, (4.0, 0.0), received=t + DT, measured=t + DT) == JUMP
    assert gate.held() == {0: ((1.0, 0.0), t)}


def test_the_jump_limit_grows_with_the_time_since_the_last_fix() -> None:
    gate, t = _held_gate((1.0, 0.0))
    assert gate.offer(0, (1.0, 0.65), received=t + DT, measured=t + DT) == JUMP  # 0.65 > 0.6
    assert gate.offer(0, (1.0, 0.55), received=t + DT, measured=t + DT) is None  # 0.55 <= 0.6
    # 0.2 s later: 0.5 + 2 * 0.2 = 0.9 m allowed
    assert gate.offer(0, (1.0, 1.4), received=t + 5 * DT, measured=t + 5 * DT) is None
    assert gate.held()[0][0] == (1.0, 1.4)


def test_the_vehicle_velocity_moves_the_expected_fix() -> None:
    options = GateOptions(jump_m=0.2, speed_m_s=0.0)
    gate, t = _held_gate((5.0, 0.0), options)
    # flying east at 2 m/s for 0.5 s: the landmark - vehicle offset shrinks by 1 m in east
    assert gate.offer(0, (4.0, 0.0), received=t + 0.5, measured=t + 0.5,
                      velocity=(2.0, 0.0)) is None
    # the same fix without the velocity is 1 m from the last one: a jump
    gate, t = _held_gate((5.0, 0.0), options)
    assert gate.offer(0, (4.0, 0.0), received=t + 0.5, measured=t + 0.5) == JUMP


def test_a_fresh_landmark_is_held_only_once_its_first_fixes_agree() -> None:
    gate = FixGate()  # confirm = 3
    assert gate.offer(0, (3.0, 0.0), received=0.0, measured=0.0) is None  # a misdetection first
    assert gate.held() == {}
    # the true fixes disagree with it: the track starts again on them
    assert gate.offer(0, (1.0, 0.0), received=DT, measured=DT) == JUMP
    assert gate.offer(0, (1.0, 0.0), received=2 * DT, measured=2 * DT) is None
    assert gate.held() == {}
    assert gate.offer(0, (1.0, 0.0), received=3 * DT, measured=3 * DT) is None
    assert gate.held() == {0: ((1.0, 0.0), 3 * DT)}


def test_confirm_one_holds_the_first_fix_at_once() -> None:
    gate = FixGate(GateOptions(confirm=1))
    assert gate.offer(7, (2.0, -1.0), received=0.0, measured=0.0) is None
    assert gate.held() == {7: ((2.0, -1.0), 0.0)}


def test_a_repeated_or_overtaken_fix_never_replaces_a_newer_one() -> None:
    gate, t = _held_gate((1.0, 0.0))
    assert gate.offer(0, (1.1, 0.0), received=t + DT, measured=t) == OUT_OF_ORDER  # same time
    assert gate.offer(0, (1.1, 0.0), received=t + DT, measured=t - DT) == OUT_OF_ORDER  # older
    assert gate.held()[0][0] == (1.0, 0.0)
    # a sender without measurement times: ordering is not judged, our clock stands in
    assert gate.offer(0, (1.1, 0.0), received=t + DT, measured=None) is None
    assert gate.held()[0][0] == (1.1, 0.0)


def test_a_landmark_that_really_moved_is_taken_after_relock_agreeing_fixes() -> None:
    gate, t = _held_gate((1.0, 0.0))  # relock = 5
    moved = (3.0, 0.0)
    for k in range(1, 5):
        assert gate.offer(0, moved, received=t + k * DT, measured=t + k * DT) == JUMP
        assert gate.held()[0][0] == (1.0, 0.0)
    assert gate.offer(0, moved, received=t + 5 * DT, measured=t + 5 * DT) is None
    assert gate.held()[0][0] == moved


def test_jumps_that_disagree_with_each_other_never_relock() -> None:
    gate, t = _held_gate((1.0, 0.0))
    for k in range(1, 20):  # outliers scattered 3 m apart: none agrees with the one before
        wild = (4.0 + 3.0 * (k % 2), 0.0)
        assert gate.offer(0, wild, received=t + k * DT, measured=t + k * DT) == JUMP
    assert gate.held()[0][0] == (1.0, 0.0)


def test_a_landmark_unseen_for_reset_after_s_starts_afresh() -> None:
    gate, t = _held_gate((1.0, 0.0))
    # 1.5 s later (reset_after_s = 1): 5 m away is no jump, but the new track needs confirming
    assert gate.offer(0, (6.0, 0.0), received=t + 1.5, measured=t + 1.5) is None
    assert gate.held() == {}


def test_landmarks_are_judged_each_against_its_own_track() -> None:
    gate, t = _held_gate((1.0, 0.0), landmark=0)
    assert gate.offer(1, (-4.0, 2.0), received=t + DT, measured=t + DT) is None  # new: no jump
    assert gate.offer(0, (-4.0, 2.0), received=t + DT, measured=t + DT) == JUMP
    gate.clear()
    assert gate.held() == {}

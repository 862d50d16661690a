"""``lpmav.onboard.vehicle.Vehicle``: the filters every decoded message passes (pure, typed
messages in, an ``Update`` out): source pinning, liveness from any message, ordering and reboots,
refused content, fixes only from the fix source, acks only for us."""
from __future__ import annotations

import math

from lpmav.onboard import messages as m
from lpmav.onboard.vehicle import FIX_NOT_FROM_SOURCE, TEXTS_KEPT, Update, Vehicle

AP = (1, 1)


def _hb(sysid: int = 1, compid: int = 1, *, flavor: m.Flavor | None = "ardupilot",
        mode: str = "GUIDED", armed: bool = False) -> m.Heartbeat:
    return m.Heartbeat(sysid, compid, flavor, mode, armed)


def _pos(boot_ms: int, east: float = 1.0, *, ids: tuple[int, int] = AP) -> m.LocalPosition:
    return m.LocalPosition(*ids, boot_ms, east, 2.0, 1.5, 0.1, 0.2, 0.0)


def _pinned(**kwargs: object) -> Vehicle:
    v = Vehicle(**kwargs)  # type: ignore[arg-type]
    assert v.handle(_hb(), 0.0).first_contact
    return v


def test_the_first_autopilot_heard_is_pinned_and_nothing_counts_before() -> None:
    v = Vehicle()
    assert v.handle(_pos(10), 0.0) == Update()            # before any heartbeat: ignored
    assert v.handle(_hb(flavor=None), 0.0) == Update()    # a GCS is no autopilot
    assert v.tm.flavor is None
    assert v.handle(_hb(7, 1, flavor="px4", mode="OFFBOARD"), 1.0).first_contact
    assert (v.tm.flavor, v.tm.sysid, v.tm.compid, v.tm.mode) == ("px4", 7, 1, "OFFBOARD")
    assert v.fix_source == (7, 1)
    assert v.handle(_pos(10), 1.1).rejects == ("from another system or component",)


def test_sysid_and_compid_choose_the_autopilot() -> None:
    v = Vehicle(sysid=2)
    assert v.handle(_hb(1), 0.0).rejects == (
        "heartbeat of an autopilot other than --sysid/--compid",)
    assert v.handle(_hb(2), 0.0).first_contact and v.tm.sysid == 2


def test_any_message_from_the_autopilot_keeps_the_link_alive() -> None:
    v = _pinned()
    v.handle(m.Other(*AP, "VFR_HUD"), 5.0)
    assert v.tm.alive_t == 5.0 and v.tm.heartbeat_t == 0.0 and v.tm.seen_t["VFR_HUD"] == 5.0
    v.handle(m.Other(2, 1, "VFR_HUD"), 6.0)  # another system: not the autopilot's liveness
    assert v.tm.alive_t == 5.0


def test_positions_are_held_in_order_and_a_reboot_is_noticed() -> None:
    v = _pinned()
    assert v.handle(_pos(5000, 1.0), 1.0).position
    assert v.tm.position == (1.0, 2.0, 1.5) and v.tm.velocity == (0.1, 0.2, 0.0)
    assert v.tm.altitude_m == 1.5 and v.tm.position_t == 1.0
    assert v.handle(_pos(5000, 9.0), 1.1).rejects == ("telemetry out of order or repeated",)
    assert v.handle(_pos(4900, 9.0), 1.2).rejects == ("telemetry out of order or repeated",)
    assert v.tm.position == (1.0, 2.0, 1.5) and v.tm.rebooted is None
    assert v.handle(_pos(200, 3.0), 1.3).position  # 4.8 s back: a reboot, not reordering
    assert v.tm.rebooted == "its time since boot went back from 5.0 s to 0.2 s"


def test_refused_content_counts_as_alive_but_moves_nothing() -> None:
    v = _pinned()
    v.handle(_pos(5000), 1.0)
    u = v.handle(m.Refused(*AP, "LOCAL_POSITION_NED", "non-finite LOCAL_POSITION_NED"), 2.0)
    assert u.rejects == ("non-finite LOCAL_POSITION_NED",) and not u.position
    assert v.tm.alive_t == 2.0 and v.tm.position_t == 1.0
    assert v.handle(_pos(5001), 2.1).position  # its clock did not move


def test_attitude_gives_the_heading_in_order() -> None:
    v = _pinned()
    assert v.tm.heading_rad is None
    v.handle(m.Attitude(*AP, 100, 0.0, 0.0, 1.25), 0.1)
    assert v.tm.heading_rad == 1.25
    assert v.handle(m.Attitude(*AP, 90, 0.0, 0.0, 3.0), 0.2).rejects == (
        "telemetry out of order or repeated",)
    assert v.tm.heading_rad == 1.25


def test_heartbeats_give_mode_and_arming_and_say_when_they_change() -> None:
    v = _pinned()
    assert v.handle(_hb(mode="GUIDED"), 1.0).events == ()
    assert v.handle(_hb(mode="GUIDED", armed=True), 2.0).events == (
        ("vehicle", "mode GUIDED, armed", "info"),)
    assert v.handle(_hb(flavor="px4"), 3.0).rejects == (
        "heartbeat of another autopilot type from the autopilot's ids",)
    assert v.tm.armed and v.tm.heartbeats == 3


def test_fixes_come_only_from_the_fix_source() -> None:
    camera = (1, 197)
    v = _pinned(fix_source=camera)
    fix = m.LandmarkFix(*camera, 3, 1.0, -2.0, 0.5)
    assert v.handle(fix, 1.0) == Update(fix=fix)
    assert v.handle(m.LandmarkFix(*AP, 3, 1.0, -2.0, 0.5), 1.1).rejects == (FIX_NOT_FROM_SOURCE,)
    assert v.tm.alive_t == 1.1  # still the autopilot's liveness
    bad = m.Refused(*camera, "LANDING_TARGET", "fix rejected: absurd offset")
    assert v.handle(bad, 1.2).rejects == ("fix rejected: absurd offset",)
    assert v.handle(m.Refused(2, 1, "LANDING_TARGET", "fix rejected: absurd offset"),
                    1.3).rejects == (FIX_NOT_FROM_SOURCE,)


def test_acks_params_status_texts_and_landed_state() -> None:
    v = _pinned(our_ids=(255, 191))
    assert v.handle(m.CommandAck(*AP, 400, 0, 255, 191), 1.0) == Update()
    assert v.handle(m.CommandAck(*AP, 176, 0, 0, 0), 1.0) == Update()  # MAVLink 1: no target
    assert v.handle(m.CommandAck(*AP, 22, 0, 254, 190), 1.0).rejects == (
        "COMMAND_ACK addressed to another system",)
    assert v.tm.acks == {400: (0, 1.0), 176: (0, 1.0)}
    v.handle(m.ParamValue(*AP, "GUID_TIMEOUT", 3.0), 1.0)
    v.handle(m.ParamValue(*AP, "BAD", math.nan), 1.0)
    v.handle(m.ParamValue(*AP, "", 1.0), 1.0)
    assert v.tm.params == {"GUID_TIMEOUT": 3.0}
    assert v.handle(m.StatusText(*AP, "PreArm: EKF", 4), 1.0).events == (
        ("autopilot", "PreArm: EKF", "warning"),)
    for k in range(TEXTS_KEPT + 5):
        v.handle(m.StatusText(*AP, f"t{k}", 6), 1.0)
    assert v.tm.text_count == TEXTS_KEPT + 6 and len(v.tm.texts) == TEXTS_KEPT
    v.handle(m.ExtendedSysState(*AP, "in_air"), 2.0)
    v.handle(m.SysStatus(*AP, 0b11, 0b01), 2.0)
    assert (v.tm.landed_state, v.tm.landed_state_t, v.tm.sensors) == ("in_air", 2.0, (3, 1))

"""The verb table, the part types and the build event kinds: one table each, read by every side."""

from __future__ import annotations

from typing import get_args

from robot_bridge import parts as bridge_parts
from robot_bridge.planner import resolve_type
from robot_bridge.protocol import HANDSHAKE_VERBS
from schemas import BuildEvent
from schemas.arm import ACTION_VERBS, ESTOP_VERBS, MOTION_VERBS, VERBS, Verb
from schemas.build import EVENT_KINDS
from schemas.parts import PART_TYPES
from service.perception.catalog import Catalog


def test_every_verb_has_its_traits() -> None:
    assert set(VERBS) == set(Verb)
    assert {"HELLO", "PING", "STATUS", "BYE"} == HANDSHAKE_VERBS
    assert {"HOME", "MOVEJ", "MOVEL", "GRIP"} == ACTION_VERBS
    assert {"PING", "STATUS", "ABORT", "RESET"} == ESTOP_VERBS
    assert {"MOVEJ", "MOVEL"} == MOTION_VERBS
    assert {"HOME", "MOVEJ", "MOVEL", "GRIP", "ABORT", "RESET"} == {v for v, t in VERBS.items() if t.controls}


def test_the_catalog_and_the_bridge_read_the_same_part_types() -> None:
    assert [(p.id, p.name) for p in PART_TYPES] == [(100, "cube"), (101, "beam"), (102, "cylinder"), (103, "prism")]
    catalog = Catalog.default()
    assert [(t.id, t.name, t.symmetry_deg) for t in catalog] == [(p.id, p.name, p.symmetry_deg) for p in PART_TYPES]
    assert {i: (t.name, t.symmetry) for i, t in bridge_parts.PART_TYPES.items()} == {
        100: ("cube", 90.0), 101: ("beam", 180.0), 102: ("cylinder", 0.0), 103: ("prism", 120.0)
    }
    assert [resolve_type(n) for n in ("cube", "beam", "cylinder", "prism")] == [100, 101, 102, 103]


def test_build_event_kinds_are_the_models() -> None:
    assert get_args(BuildEvent.model_fields["kind"].annotation) == EVENT_KINDS
    assert EVENT_KINDS[0] == "accepted" and {"done", "aborted", "failed"} <= set(EVENT_KINDS)

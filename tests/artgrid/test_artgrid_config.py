"""Config validation, dict round trip and overrides."""

from __future__ import annotations

import json

import pytest

from service.artgrid import ARTgridConfig, LevelConfig
from service.artgrid.config import ALIGN_POLICIES, ALIGN_POLICY


def test_defaults_are_the_papers() -> None:
    cfg = ARTgridConfig()
    assert (cfg.ga1.vigilance, cfg.ga1.beta, cfg.ga2.vigilance, cfg.ga2.beta) == (0.58, 0.1, 0.81, 0.08)
    assert (cfg.ga1.shadow_alpha, cfg.ga1.shadow_lmax, cfg.ga1.ras_weights) == (0.8, 10, (0.4, 0.2, 0.2, 0.2))
    assert (cfg.ga2.shadow_alpha, cfg.ga2.shadow_lmax, cfg.ga2.ras_weights) == (0.5, 6, (0.3, 0.4, 0.15, 0.15))
    assert cfg.shape == (200, 200) and cfg.registration and not cfg.flat and cfg.choice == "score"


def test_dict_round_trip_is_json_able() -> None:
    cfg = ARTgridConfig(shape=(30, 40), flat=True, choice="fuzzy")
    text = json.dumps(cfg.to_dict())
    assert ARTgridConfig.from_dict(json.loads(text)) == cfg


def test_from_dict_missing_keys_take_defaults_and_unknown_keys_fail() -> None:
    assert ARTgridConfig.from_dict({"ga2": {"vigilance": 0.9}}).ga2.beta == 0.08
    with pytest.raises(ValueError, match="unknown config key"):
        ARTgridConfig.from_dict({"vigilence": 0.9})
    with pytest.raises(ValueError, match="unknown level config key"):
        ARTgridConfig.from_dict({"ga1": {"rho": 0.9}})


def test_overrides_dotted_and_aliases() -> None:
    cfg = ARTgridConfig().with_overrides({"rho1": 0.6, "beta2": 0.2, "ga2.shadow_lmax": 3, "flat": True})
    assert (cfg.ga1.vigilance, cfg.ga2.beta, cfg.ga2.shadow_lmax, cfg.flat) == (0.6, 0.2, 3, True)
    bads: tuple[dict[str, object], ...] = (
        {"ga3.beta": 0.1}, {"ga1.nope": 1}, {"nope": 1}, {"ga1": {}}, {"ga1.beta.x": 1},
    )
    for bad in bads:
        with pytest.raises(ValueError, match="unknown config override"):
            ARTgridConfig().with_overrides(bad)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"vigilance": 1.1}, "vigilance"),
        ({"beta": -0.1}, "beta"),
        ({"law": "hebb"}, "law"),
        ({"shadow_alpha": 2.0}, "shadow_alpha"),
        ({"shadow_lmax": 0}, "shadow_lmax"),
        ({"shadow_lmax": 2.5}, "shadow_lmax"),
        ({"shadow_k": 3}, "shadow_k"),
        ({"ras_weights": (0.5, 0.5, 0.5, 0.5)}, "ras_weights"),
        ({"ras_weights": (1.0, 0.0)}, "ras_weights"),
        ({"ras_limit": 1.5}, "ras_limit"),
        ({"d_min": 15.0, "d_max": 8.0}, "d_min"),
        ({"d_min": float("nan")}, "d_min"),
        ({"vigilance": True}, "vigilance"),
    ],
)
def test_level_validation_names_the_field(kwargs: dict[str, object], field: str) -> None:
    args: dict[str, object] = {"vigilance": 0.5, "beta": 0.1, **kwargs}
    with pytest.raises(ValueError, match=field):
        LevelConfig(**args)  # type: ignore[arg-type]


def test_negative_ras_weights_allowed_when_abs_sum_is_one() -> None:
    assert LevelConfig(0.5, 0.1, ras_weights=(0.5, -0.5, 0.0, 0.0)).ras_weights == (0.5, -0.5, 0.0, 0.0)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"shape": (0, 5)}, "shape"), ({"shape": (5,)}, "shape"), ({"registration": 1}, "registration"),
     ({"choice": "best"}, "choice"), ({"choice_alpha": 0.0}, "choice_alpha"), ({"ga1": 0.5}, "ga1")],
)
def test_network_validation_names_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ValueError, match=field):
        ARTgridConfig(**kwargs)  # type: ignore[arg-type]


def test_align_policy_is_stored_and_a_config_without_it_keeps_the_first_rules() -> None:
    assert max(ALIGN_POLICIES) == ALIGN_POLICY and ARTgridConfig().align_policy == ALIGN_POLICY
    assert ARTgridConfig().to_dict()["align_policy"] == ALIGN_POLICY
    old = ARTgridConfig().to_dict()
    del old["align_policy"]  # written before the field existed
    assert ARTgridConfig.from_dict(old).align_policy == 1
    for known in ALIGN_POLICIES:
        cfg = ARTgridConfig(align_policy=known)
        assert ARTgridConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg
    with pytest.raises(ValueError, match=r"align_policy 99 is not known to this build"):
        ARTgridConfig.from_dict({"align_policy": 99})
    for bad in (0, True, 1.0, "1"):
        with pytest.raises(ValueError, match="align_policy"):
            ARTgridConfig(align_policy=bad)  # type: ignore[arg-type]

"""Parameters of an ARTgrid network: one :class:`LevelConfig` per level and the network-wide
:class:`ARTgridConfig`.

Both are frozen dataclasses validated on construction, so a config that exists is a config that
works. ``ARTgridConfig.to_dict`` / ``from_dict`` give a JSON-able nested form; ``from_dict`` is
strict about unknown keys (a typo must not silently fall back to a default) and fills missing
keys with defaults.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["ALIGN_POLICIES", "ALIGN_POLICY", "ARTgridConfig", "LevelConfig"]

_LAWS = ("proportional", "fuzzy")
_CHOICES = ("score", "fuzzy")
_REGISTRATIONS = ("none", "centroid", "align")
#: Largest alignment window (units per axis); the search's cost grows with it.
MAX_ALIGN_WINDOW = 48
#: The align policies this build knows, oldest first (see ``ARTgridConfig.align_policy``); the last is the default.
ALIGN_POLICIES = (1, 2)
ALIGN_POLICY = ALIGN_POLICIES[-1]
_ALIASES = {
    "rho1": "ga1.vigilance",
    "rho2": "ga2.vigilance",
    "beta1": "ga1.beta",
    "beta2": "ga2.beta",
}


def _real(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    out = float(value)
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def _unit(name: str, value: Any) -> float:
    out = _real(name, value)
    if not 0.0 <= out <= 1.0:
        raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
    return out


def _integer(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class LevelConfig:
    """Parameters of one ARTgrid level (Ga1 or Ga2).

    Parameters
    ----------
    vigilance : float
        rho in [0, 1]: a category resonates when its adapted resonance m' reaches it.
    beta : float
        Learning rate in [0, 1] for the weights (eq. 1 or 2) and the object matrix.
    law : {"proportional", "fuzzy"}
        "proportional" is eq. (2), weights move both ways; "fuzzy" is eq. (1), weights only shrink.
    shadow_alpha : float
        alpha in [0, 1] of the shadow transform (eq. 5).
    shadow_lmax : int
        l_max >= 1; cells at L1 distance d < l_max from the structure receive shadow
        (``1`` switches the transform off).
    shadow_k : {1, 2}
        Linear (alpha / d) or quadratic (alpha / d**2) fall-off.
    ras_weights : tuple of 4 floats
        v = (v1, v2, v3, v4) of the Resonance Adaptation Subsystem, sum |v_i| = 1.
    ras_limit : float
        Largest share of the remaining resonance gap the RAS may add or remove, in [0, 1].
    d_min, d_max : float
        Elasticity ramp of object centres (eq. 7 corrected): full match up to ``d_min``,
        none from ``d_max`` on; ``0 <= d_min < d_max``.

    Notes
    -----
    ``shadow_alpha``, ``shadow_lmax`` and ``ras_weights`` default to the Ga2 values of the design
    so that every field after ``law`` can be given by keyword.

    Examples
    --------
    >>> LevelConfig(vigilance=0.7, beta=0.1).ras_weights
    (0.3, 0.4, 0.15, 0.15)
    >>> LevelConfig(vigilance=1.5, beta=0.1)
    Traceback (most recent call last):
    ...
    ValueError: vigilance must lie in [0, 1], got 1.5
    """

    vigilance: float
    beta: float
    law: Literal["proportional", "fuzzy"] = "proportional"
    shadow_alpha: float = 0.5
    shadow_lmax: int = 6
    shadow_k: Literal[1, 2] = 1
    ras_weights: tuple[float, float, float, float] = (0.3, 0.4, 0.15, 0.15)
    ras_limit: float = 0.3
    d_min: float = 8.0
    d_max: float = 15.0

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "vigilance", _unit("vigilance", self.vigilance))
        set_(self, "beta", _unit("beta", self.beta))
        if self.law not in _LAWS:
            raise ValueError(f"law must be one of {_LAWS}, got {self.law!r}")
        set_(self, "shadow_alpha", _unit("shadow_alpha", self.shadow_alpha))
        lmax = _integer("shadow_lmax", self.shadow_lmax)
        if lmax < 1:
            raise ValueError(f"shadow_lmax must be >= 1, got {lmax}")
        set_(self, "shadow_lmax", lmax)
        if isinstance(self.shadow_k, bool) or self.shadow_k not in (1, 2):
            raise ValueError(f"shadow_k must be 1 or 2, got {self.shadow_k!r}")
        weights = self.ras_weights
        if isinstance(weights, str | bytes) or not hasattr(weights, "__len__") or len(weights) != 4:
            raise ValueError(f"ras_weights must be 4 numbers, got {weights!r}")
        v = tuple(_real(f"ras_weights[{i}]", w) for i, w in enumerate(weights))
        if abs(sum(abs(w) for w in v) - 1.0) > 1e-6:
            raise ValueError(f"ras_weights must satisfy sum |v_i| = 1 (within 1e-6), got {v!r}")
        set_(self, "ras_weights", v)
        set_(self, "ras_limit", _unit("ras_limit", self.ras_limit))
        d_min = _real("d_min", self.d_min)
        d_max = _real("d_max", self.d_max)
        if d_min < 0.0:
            raise ValueError(f"d_min must be >= 0, got {d_min}")
        if not d_min < d_max:
            raise ValueError(f"d_min must be smaller than d_max, got d_min={d_min}, d_max={d_max}")
        set_(self, "d_min", d_min)
        set_(self, "d_max", d_max)

    def to_dict(self) -> dict[str, Any]:
        """Return the fields as a JSON-able dict (``ras_weights`` as a list)."""
        out = dataclasses.asdict(self)
        out["ras_weights"] = list(self.ras_weights)
        return out

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], *, base: LevelConfig | None = None) -> LevelConfig:
        """Build a level config from ``d``; missing keys come from ``base`` (or raise if no base).

        Unknown keys raise ValueError.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"a level config must be a mapping, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        unknown = sorted(set(d) - set(names))
        if unknown:
            raise ValueError(f"unknown level config key(s): {', '.join(map(str, unknown))}")
        values: dict[str, Any] = dict(base.__dict__) if base is not None else {}
        values.update(d)
        if "ras_weights" in values and isinstance(values["ras_weights"], list):
            values["ras_weights"] = tuple(values["ras_weights"])
        missing = [n for n in ("vigilance", "beta") if n not in values]
        if missing:
            raise ValueError(f"level config is missing {', '.join(missing)}")
        return cls(**values)


def _default_ga1() -> LevelConfig:
    return LevelConfig(
        vigilance=0.58, beta=0.1, shadow_alpha=0.8, shadow_lmax=10, ras_weights=(0.4, 0.2, 0.2, 0.2)
    )


def _default_ga2() -> LevelConfig:
    return LevelConfig(
        vigilance=0.81, beta=0.08, shadow_alpha=0.5, shadow_lmax=6, ras_weights=(0.3, 0.4, 0.15, 0.15)
    )


@dataclass(frozen=True)
class ARTgridConfig:
    """Network-wide parameters.

    Parameters
    ----------
    ga1, ga2 : LevelConfig
        Level parameters; the defaults are the paper's rho/beta with the design's shadow and RAS
        starting values.
    shape : tuple of 2 ints
        Grid size (rows m, columns n) of every input.
    registration : {"align", "centroid", "none"}
        How an input is translated before matching. "centroid" moves its centroid (of the objects; of the
        grid's activity without objects) to the grid centre; "align" takes that as the first guess and then
        searches, for the candidates that matter, the shift within ``align_window`` that maximises
        resonance with each one's prototype (see ``alignment``); "none" matches the input where it is.
        ``True`` and ``False`` are accepted as "centroid" and "none" (the values of configurations written
        before alignment existed), and :meth:`from_dict` reads a configuration without this key as
        "centroid", so a memory learned with centroid registration is never re-interpreted.
    align_window : int
        Largest shift (units per axis, 0 to 48) of the alignment search around the centroid guess;
        0 gives exactly the centroid behaviour.
    align_policy : int
        Version of the rules ``registration="align"`` decides by (which candidates are aligned, how Ga2's
        children are scored and chosen, see ``network``). A stored configuration carries it, so a memory
        replays under the rules it learned by: every version in :data:`ALIGN_POLICIES` stays selectable, a new
        configuration takes the newest, :meth:`from_dict` reads a configuration without this key as 1 (the
        rules of the builds before the key existed), and a version this build does not know is refused with a
        ValueError naming it. It has no effect with centroid registration or ``align_window=0``. Version 1:
        Ga2 takes its best passing child by score; version 2 (default): by score plus a commitment margin
        that prefers a child learned many times over a newer sibling scoring slightly higher (see ``network``).
    flat : bool
        Comparison mode without Ga1: Ga2 is searched over all its categories.
    choice : {"score", "fuzzy"}
        Rank candidates by the adapted resonance m' or by the Fuzzy ART choice
        T = |I ^ W| / (choice_alpha + |W|).
    choice_alpha : float
        The choice parameter (> 0) used when ``choice == "fuzzy"``.

    Examples
    --------
    >>> cfg = ARTgridConfig().with_overrides({"rho2": 0.85, "registration": "centroid"})
    >>> cfg.ga2.vigilance, cfg.registration, ARTgridConfig().registration
    (0.85, 'centroid', 'align')
    >>> ARTgridConfig.from_dict(cfg.to_dict()) == cfg
    True
    """

    ga1: LevelConfig = field(default_factory=_default_ga1)
    ga2: LevelConfig = field(default_factory=_default_ga2)
    shape: tuple[int, int] = (200, 200)
    registration: Literal["none", "centroid", "align"] = "align"
    align_window: int = 12
    align_policy: int = ALIGN_POLICY
    flat: bool = False
    choice: Literal["score", "fuzzy"] = "score"
    choice_alpha: float = 0.001

    def __post_init__(self) -> None:
        for name in ("ga1", "ga2"):
            if not isinstance(getattr(self, name), LevelConfig):
                raise ValueError(f"{name} must be a LevelConfig, got {type(getattr(self, name)).__name__}")
        shape = self.shape
        if isinstance(shape, str | bytes) or not hasattr(shape, "__len__") or len(shape) != 2:
            raise ValueError(f"shape must be two positive integers (rows, columns), got {shape!r}")
        rows, cols = (_integer(f"shape[{i}]", s) for i, s in enumerate(shape))
        if rows < 1 or cols < 1:
            raise ValueError(f"shape must be two positive integers (rows, columns), got {shape!r}")
        object.__setattr__(self, "shape", (rows, cols))
        reg = self.registration
        if isinstance(reg, bool):
            object.__setattr__(self, "registration", "centroid" if reg else "none")
        elif reg not in _REGISTRATIONS:
            raise ValueError(f"registration must be one of {_REGISTRATIONS} (or a bool), got {reg!r}")
        window = _integer("align_window", self.align_window)
        if not 0 <= window <= MAX_ALIGN_WINDOW:
            raise ValueError(f"align_window must lie in [0, {MAX_ALIGN_WINDOW}], got {window}")
        policy = self.align_policy
        if isinstance(policy, bool) or not isinstance(policy, int) or policy not in ALIGN_POLICIES:
            raise ValueError(
                f"align_policy {policy!r} is not known to this build (it knows {', '.join(map(str, ALIGN_POLICIES))})"
            )
        if not isinstance(self.flat, bool):
            raise ValueError(f"flat must be a bool, got {self.flat!r}")
        if self.choice not in _CHOICES:
            raise ValueError(f"choice must be one of {_CHOICES}, got {self.choice!r}")
        alpha = _real("choice_alpha", self.choice_alpha)
        if alpha <= 0.0:
            raise ValueError(f"choice_alpha must be > 0, got {alpha}")
        object.__setattr__(self, "choice_alpha", alpha)

    def to_dict(self) -> dict[str, Any]:
        """Return a JSON-able nested dict (levels as dicts, ``shape`` as a list)."""
        return {
            "ga1": self.ga1.to_dict(),
            "ga2": self.ga2.to_dict(),
            "shape": list(self.shape),
            "registration": self.registration,
            "align_window": self.align_window,
            "align_policy": self.align_policy,
            "flat": self.flat,
            "choice": self.choice,
            "choice_alpha": self.choice_alpha,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ARTgridConfig:
        """Inverse of :meth:`to_dict`: unknown keys raise ValueError, missing keys take defaults.

        The exceptions are ``registration``: a configuration without it predates alignment and was learned with
        centroid registration, so it loads as "centroid"; and ``align_policy``: one without it predates the
        versioned align rules and loads as 1.
        """
        if not isinstance(d, Mapping):
            raise ValueError(f"a config must be a mapping, got {type(d).__name__}")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ValueError(f"unknown config key(s): {', '.join(map(str, unknown))}")
        default = cls()
        values: dict[str, Any] = {}
        for name in ("ga1", "ga2"):
            if name in d:
                level = d[name]
                values[name] = (
                    level if isinstance(level, LevelConfig)
                    else LevelConfig.from_dict(level, base=getattr(default, name))
                )
        values["registration"] = "centroid"
        values["align_policy"] = 1
        for name in ("shape", "registration", "align_window", "align_policy", "flat", "choice", "choice_alpha"):
            if name in d:
                values[name] = d[name]
        if "shape" in values and isinstance(values["shape"], list):
            values["shape"] = tuple(values["shape"])
        return cls(**values)

    def with_overrides(self, overrides: Mapping[str, Any]) -> ARTgridConfig:
        """Return a copy with dotted-key overrides applied.

        Keys are field names (``"registration"``), level fields (``"ga2.vigilance"``) or the
        aliases ``rho1``, ``rho2``, ``beta1``, ``beta2``.
        """
        if not isinstance(overrides, Mapping):
            raise ValueError(f"overrides must be a mapping, got {type(overrides).__name__}")
        tree = self.to_dict()
        for raw_key, value in overrides.items():
            key = _ALIASES.get(raw_key, raw_key)
            if not isinstance(key, str):
                raise ValueError(f"override keys must be strings, got {raw_key!r}")
            parts = key.split(".")
            if len(parts) == 1:
                if parts[0] in ("ga1", "ga2") or parts[0] not in tree:
                    raise ValueError(f"unknown config override {raw_key!r}")
                tree[parts[0]] = value
            elif len(parts) == 2 and parts[0] in ("ga1", "ga2"):
                if parts[1] not in tree[parts[0]]:
                    raise ValueError(f"unknown config override {raw_key!r}")
                tree[parts[0]][parts[1]] = value
            else:
                raise ValueError(f"unknown config override {raw_key!r}")
        return ARTgridConfig.from_dict(tree)

"""QoS settings written in tree files, checked at load time and turned into rclpy
profiles only at bind time (this module imports rclpy lazily)."""
from __future__ import annotations

from typing import Any

#: Named starting points; a mapping may override any setting of one of them.
PRESETS: dict[str, dict[str, Any]] = {
    "default": {"depth": 10, "reliability": "reliable", "durability": "volatile", "history": "keep_last"},
    "sensor_data": {"depth": 5, "reliability": "best_effort", "durability": "volatile", "history": "keep_last"},
    # For state topics published once or rarely (a map, a mode): late joiners get the last value.
    "latched": {"depth": 1, "reliability": "reliable", "durability": "transient_local", "history": "keep_last"},
}
CHOICES = {
    "reliability": ("reliable", "best_effort"),
    "durability": ("volatile", "transient_local"),
    "history": ("keep_last", "keep_all"),
}

QOS_SCHEMA: dict[str, Any] = {
    "anyOf": [
        {"type": "string", "enum": sorted(PRESETS)},
        {
            "type": "object",
            "properties": {
                "preset": {"type": "string", "enum": sorted(PRESETS)},
                "depth": {"type": "integer", "minimum": 1},
                **{k: {"type": "string", "enum": list(v)} for k, v in CHOICES.items()},
            },
            "additionalProperties": False,
        },
    ]
}


def parse_qos(value: Any) -> tuple[tuple[str, Any], ...]:
    """Check a ``qos:`` value; returns a hashable description (subscriptions are shared by it).

    Raises ValueError with a message that names the bad setting.
    """
    if value is None:
        value = "default"
    if isinstance(value, str):
        if value not in PRESETS:
            raise ValueError(f"unknown QoS preset {value!r} (presets: {', '.join(sorted(PRESETS))})")
        return tuple(sorted(PRESETS[value].items()))
    if not isinstance(value, dict):
        raise ValueError("qos must be a preset name or a mapping of depth/reliability/durability/history")
    settings = dict(PRESETS[value.get("preset", "default")] if value.get("preset", "default") in PRESETS else {})
    for key, item in value.items():
        if key == "preset":
            if item not in PRESETS:
                raise ValueError(f"unknown QoS preset {item!r} (presets: {', '.join(sorted(PRESETS))})")
        elif key == "depth":
            if isinstance(item, bool) or not isinstance(item, int) or item < 1:
                raise ValueError(f"qos depth must be a whole number >= 1, got {item!r}")
            settings["depth"] = item
        elif key in CHOICES:
            if item not in CHOICES[key]:
                raise ValueError(f"qos {key} must be one of {', '.join(CHOICES[key])}, got {item!r}")
            settings[key] = item
        else:
            raise ValueError(f"unknown qos setting {key!r} (settings: preset, depth, {', '.join(CHOICES)})")
    return tuple(sorted(settings.items()))


def to_profile(description: tuple[tuple[str, Any], ...]) -> Any:
    """The rclpy QoSProfile for a description from :func:`parse_qos`."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    s = dict(description)
    return QoSProfile(
        depth=s["depth"],
        reliability=ReliabilityPolicy.RELIABLE if s["reliability"] == "reliable" else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if s["durability"] == "transient_local" else DurabilityPolicy.VOLATILE,
        history=HistoryPolicy.KEEP_LAST if s["history"] == "keep_last" else HistoryPolicy.KEEP_ALL,
    )


def latched_profile(depth: int = 1) -> Any:
    """The ``latched`` preset as an rclpy profile (the executor's ~/tree and its viewers);
    a viewer that must not lose a snapshot between two spins asks for more ``depth``."""
    return to_profile(parse_qos({"preset": "latched", "depth": depth}))

"""MJCF pieces shared by the task scenes: explicit contact pairs, the table, frictions."""

from __future__ import annotations

HAND_FRICTION = "1.5 1.5 0.005 0.0001 0.0001"
BOARD_FRICTION = "0.3 0.3 0.005 0.0001 0.0001"
TABLE_FRICTION = "0.7 0.7 0.01 0.01 0.01"  # rolling friction keeps round objects put
TABLE_HALF = (0.25, 0.32, 0.02)


def pairs(geoms_a, geoms_b, friction: str, condim: int = 3) -> str:
    """`<pair>` elements between every geom of `geoms_a` and every geom of `geoms_b`."""
    return "\n".join(
        f'<pair geom1="{a}" geom2="{b}" condim="{condim}" friction="{friction}"/>'
        for a in geoms_a
        for b in geoms_b
    )


def table(name: str = "table") -> str:
    """A table body `name` with top geom `{name}_top` (top face at the body origin) and legs."""
    tx, ty, tz = TABLE_HALF
    legs = "".join(
        f'<geom type="box" pos="{sx * (tx - 0.02)} {sy * (ty - 0.02)} -0.4" size="0.015 0.015 0.38"'
        f' rgba="0.45 0.33 0.22 1"/>'
        for sx in (-1, 1)
        for sy in (-1, 1)
    )
    return (
        f'<body name="{name}" pos="0.4 -0.2 -0.1">'
        f'<geom name="{name}_top" type="box" pos="0 0 {-tz}" size="{tx} {ty} {tz}" '
        f'rgba="0.62 0.47 0.32 1"/>{legs}</body>'
    )

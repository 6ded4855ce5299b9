"""Blendshape takes through the method (SPEC "Blendshape takes", B1-B2): regions of channels are the points.

A weight take runs through the same steps as a point take, carried as points: channel ``n`` is a point at
``(w_n, 0, 0)`` (`offline.blendshapes.take_of`), so filtering, the graphs, segments, the bank, the searches and the
stream's rings are the point method's own code, and the stream equals offline for weights as it does for points.
What differs is here:

- B1, step 4 per region (`region_components`): a region's displacement ``D_r(t) = W_r(t) - W0_r`` lives in
  ``R^{d_r}``; its mean-removed covariance's top eigenvector ``u`` (signed so its largest-magnitude coordinate is
  positive) is the region's component, and ``G(t) = u . D_r(t)``. Step 5 is not run. Components are numbered in
  decreasing ``m`` (the square root of the top eigenvalue; ties: `offline.blendshapes.REGIONS` order). A region
  whose ``m`` is at most ``static_ratio`` of the largest is static (step 3's rule), like gaze and unknown channels
  in no component. The graph is the point method's mean of ``axis_n . D_n`` over the members, so each member's
  axis is ``d_r u_n``.
- The counter-pose (R4) on the trigger's region is ``-(u u^T)(W(t_p) - W(o))`` (`project_on_axis`).
- R5's weights are 1 on the participating regions' channels and 0 elsewhere (no falloff: no geometry).
- R6 for weights: the gain that gives ``rho`` of the rise is found on the clipped wind-up (weights resting at
  0 cannot go below it, so the channels with room go further), and no channel of the wind-up moves by more than
  `SIZE_SHARE` of the trigger region's largest channel rise (a pucker no larger than half the smile after it).
- B2 (`WeightBounds`): an output channel with ``w > 0`` inside a window is clipped to ``[0, max(1, that channel's
  maximum in the calibration take)]``; channels of regions that take no part are their filtered input.

One mode per region: a channel belongs to one component in the model (``label``), so SPEC B1's ``modes`` is 1 here
(its default).
"""

from __future__ import annotations

import math

import numpy as np

from offline.blendshapes import WEIGHT_UNITS, region_indices
from offline.components import Components

SIZE_SHARE = 0.5  # a wind-up moves no channel by more than this share of its trigger region's largest rise
CLEAR_SHARE = 0.1  # a region axis coefficient under this share of the region's largest is (nearly) 0
# The antagonists of each region: channels (by name prefix) that pull one way, and those that pull the other.
# Sideways pairs (mouthLeft/Right, jawLeft/Right) stay out; the jaw region holds none of mouthClose's and
# mouthPress's channels, so its wind-up is a small closing from its own rest.
ANTAGONISTS: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "mouth": (
        ("mouthSmile", "mouthStretch", "mouthLowerDown", "mouthUpperUp", "mouthDimple"),
        ("mouthFrown", "mouthPress", "mouthPucker", "mouthFunnel", "mouthRoll", "mouthClose", "mouthShrug"),
    ),
    "brows": (("browInnerUp", "browOuterUp"), ("browDown",)),
    "left_eye": (("eyeWideLeft",), ("eyeSquintLeft",)),
    "right_eye": (("eyeWideRight",), ("eyeSquintRight",)),
    "cheeks_nose": (("noseSneer", "cheekSquint"), ("cheekPuff",)),
}


# A table as a model keeps it: (region, the side that pulls one way, the side that pulls the other), by prefix.
AntagonistTable = tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...]


def antagonist_table(overrides: AntagonistTable | None = None) -> dict[str, tuple[tuple[str, ...], tuple[str, ...]]]:
    """`ANTAGONISTS` with ``overrides`` (a model's ``Settings.antagonists``) in place of their regions' entries; an
    override with both sides empty takes the region out of the table."""
    table = dict(ANTAGONISTS)
    for region, one, other in overrides or ():
        if one or other:
            table[region] = (tuple(one), tuple(other))
        else:
            table.pop(region, None)
    return table


def parse_antagonists(data: object, source: str) -> AntagonistTable:
    """An antagonist table from JSON ``{"region": [["prefix", ...], ["prefix", ...]], ...}`` (``null`` or
    ``[[], []]`` takes a region out); ValueError naming ``source`` and the entry for anything else."""
    from offline.blendshapes import REGIONS

    if not isinstance(data, dict):
        raise ValueError(f"{source}: the antagonists must be a JSON object of regions, got {type(data).__name__}")
    out = []
    for region, sides in data.items():
        if sides == [[], []]:
            sides = None
        if region not in REGIONS or region == "jaw" and sides is not None:
            known = ", ".join(r for r in REGIONS if r != "jaw")
            raise ValueError(f"{source}: {region!r} is no region with antagonists (regions: {known})")
        if sides is None:
            sides = [[], []]
        if not (
            isinstance(sides, list)
            and len(sides) == 2
            and all(isinstance(s, list) and all(isinstance(n, str) and n for n in s) for s in sides)
        ):
            raise ValueError(f"{source}: {region!r} must be two lists of channel name prefixes, got {sides!r}")
        both = set(sides[0]) & set(sides[1])
        if both:
            raise ValueError(f"{source}: {region!r} has {sorted(both)[0]!r} on both sides")
        out.append((str(region), tuple(sides[0]), tuple(sides[1])))
    return tuple(out)


MAX_TABLE_BYTES = 1 << 20  # an antagonist table is a few hundred bytes
MAX_TABLE_DEPTH = 4


def read_antagonists(path: str) -> AntagonistTable:
    """`parse_antagonists` of a JSON file; ValueError (one line naming the file) when it is no regular file,
    cannot be read, is larger than `MAX_TABLE_BYTES` or nests deeper than a table does."""
    import json

    from offline import bounded_json
    from offline.errors import TakeError
    from offline.files import check_input

    try:
        st = check_input(path, missing="no such antagonist file")  # a FIFO would block open() for ever
        if st.st_size > MAX_TABLE_BYTES:
            raise ValueError(f"{path}: {st.st_size} bytes; an antagonist table is at most {MAX_TABLE_BYTES}")
        with open(path, encoding="utf-8") as f:
            data = bounded_json.loads(f.read(), MAX_TABLE_DEPTH)
    except TakeError as exc:
        raise ValueError(str(exc)) from None
    except bounded_json.TooDeepError as exc:
        raise ValueError(f"{path}: {exc}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot read it ({exc.__class__.__name__})") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON (line {exc.lineno}: {exc.msg})") from None
    return parse_antagonists(data, path)


def is_weight_units(units: str) -> bool:
    """Whether a take's or a model's ``units`` say it carries blendshape weights (`offline.blendshapes.take_of`)."""
    return units == WEIGHT_UNITS


def in_regions(names: list[str] | None, count: int) -> np.ndarray:
    """(N,) bool: the channels of B1's analysed regions (gaze, rotations and unknown names are in none)."""
    mask = np.zeros(count, dtype=bool)
    for idx in region_indices(names or []).values():
        mask[idx] = True
    return mask


def region_components(
    x_f: np.ndarray,
    x0: np.ndarray,
    names: list[str] | None,
    analysed: np.ndarray,
    static_ratio: float,
    antagonists: AntagonistTable | None = None,
) -> tuple[Components, np.ndarray]:
    """B1's components of a weight take carried as points.

    Parameters
    ----------
    x_f : (T, N, 3) float
        The filtered take, channel ``n``'s weight in ``x_f[:, n, 0]``.
    x0 : (N, 3) float
        Neutral pose.
    names : list[str] | None
        Canonical channel names (`offline.blendshapes`).
    analysed : (N,) bool
        Channels present in most frames; the others take no part.
    static_ratio : float
        A region whose ``m`` is at most this share of the largest region's is static.
    antagonists : AntagonistTable | None
        Overrides of the default antagonist table (`antagonist_table`).

    Returns
    -------
    components : Components
        ``axis`` (N, 3): ``(d_r u_n, 0, 0)`` on a member, 0 elsewhere; ``label`` by decreasing ``m``; ``seeds``
        each region's channel with the largest ``|u_n|``; ``strength`` each component's ``m``.
    magnitude : (N,) float64
        Each channel's region's ``m`` (0 outside a region).
    """
    count = x0.shape[0]
    table = antagonist_table(antagonists)
    found = []  # (m, order, members, u)
    for order, (region, idx) in enumerate(region_indices(names or []).items()):
        idx = idx[analysed[idx]]
        if idx.size == 0:
            continue
        d = x_f[:, idx, 0] - x0[idx, 0]
        d = d - d.mean(axis=0)
        cov = d.T @ d / max(1, d.shape[0] - 1)
        values, vectors = np.linalg.eigh(np.atleast_2d(cov))
        u = with_antagonists(vectors[:, -1], [names[n] for n in idx] if names else [], region, table)
        if u[np.argmax(np.abs(u))] < 0:
            u = -u
        found.append((float(np.sqrt(max(values[-1], 0.0))), order, idx, u))
    magnitude = np.zeros(count)
    for m, _, idx, _ in found:
        magnitude[idx] = m
    top = max((f[0] for f in found), default=0.0)
    moving = [f for f in found if top > 0.0 and f[0] > static_ratio * top]
    moving.sort(key=lambda f: (-f[0], f[1]))
    axis = np.zeros((count, 3))
    label = np.full(count, -1, dtype=np.int64)
    members, seeds, strength = [], [], []
    for c, (m, _, idx, u) in enumerate(moving):
        axis[idx, 0] = idx.size * u
        label[idx] = c
        members.append(np.sort(idx))
        seeds.append(int(idx[np.argmax(np.abs(u))]))
        strength.append(m)
    comps = Components(
        axis=axis,
        label=label,
        members=members,
        strength=np.asarray(strength, dtype=np.float64),
        seeds=np.asarray(seeds, dtype=np.int64),
    )
    return comps, magnitude


def with_antagonists(
    u: np.ndarray,
    names: list[str],
    region: str,
    table: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = ANTAGONISTS,
) -> np.ndarray:
    """A region's unit axis ``u`` with its antagonists on it (`ANTAGONISTS`): where the take's own PCA gives a
    channel a clear coefficient (at least `CLEAR_SHARE` of the largest) it stands, whatever its sign; a channel of
    the table that it leaves (nearly) at 0 gets the table's sign, opposite to the channels it opposes, with the
    region's typical clear coefficient (their median magnitude); then ``u`` is made unit again. The side that
    leads is the one whose clear coefficients weigh more; a region with no clear coefficient of the table, or a
    short take that moved only one side, gets both sides: then the graph reads a frown as the opposite of a
    smile, and the counter-pose raises the antagonists by itself. ``table``: `ANTAGONISTS` or a model's
    (`antagonist_table`)."""
    entry = table.get(region)
    if entry is None or not names or u.size < 2:
        return u
    side = np.zeros(u.size)
    for sign, prefixes in ((1.0, entry[0]), (-1.0, entry[1])):
        for n, name in enumerate(names):
            if name.startswith(prefixes):
                side[n] = sign
    top = float(np.abs(u).max())
    clear = np.abs(u) >= CLEAR_SHARE * top
    if top == 0.0 or not (side != 0).any():
        return u
    weight = float(np.sum(side[clear] * u[clear]))
    if weight == 0.0:
        return u
    lead = math.copysign(1.0, weight)  # the sign u gives the table's first side
    fill = (side != 0) & ~clear
    if not fill.any():
        return u
    out = u.copy()
    out[fill] = lead * side[fill] * float(np.median(np.abs(u[clear])))
    return out / float(np.linalg.norm(out))


def project_on_axis(delta: np.ndarray, axis: np.ndarray, mine: np.ndarray) -> None:
    """``delta[mine] = (u u^T) delta[mine]`` in place, ``u`` the component's unit axis (its members' ``axis / d_r``,
    first coordinate): the counter-pose's projection onto the trigger's region axis (B1)."""
    u = axis[mine, 0] / mine.size
    coef = float(u @ delta[mine, 0])
    delta[mine] = 0.0
    delta[mine, 0] = coef * u


def channel_bounds(weights: np.ndarray) -> np.ndarray:
    """(N,) B2's upper bounds: ``max(1, the channel's largest finite weight)`` of the calibration take (T, N)."""
    finite = np.where(np.isfinite(weights), weights, -np.inf)
    top = finite.max(axis=0) if finite.shape[0] else np.full(weights.shape[1], -np.inf)
    return np.maximum(1.0, top)


class WeightBounds:
    """B2 for a weight model's output frames: clipped to ``[0, upper]`` where they blend.

    ``upper`` (N,) from the model; ``moving`` (N,) bool, the channels of components (the paper's method blends
    these and keeps every other channel at its filtered input). `of` gives a model's, or None for points.
    """

    @classmethod
    def of(cls, model) -> WeightBounds | None:
        return cls(model.upper, model.label) if model.upper is not None else None

    def __init__(self, upper: np.ndarray, label: np.ndarray):
        self.upper = np.asarray(upper, dtype=np.float64)
        self.moving = np.flatnonzero(label >= 0)
        self.still = np.flatnonzero(label < 0)

    def clip(self, out: np.ndarray, support: np.ndarray) -> None:
        """Clip ``out[support, 0]`` (N, 3) in place to ``[0, upper]``."""
        out[support, 0] = np.clip(out[support, 0], 0.0, self.upper[support])

    def wind_up(self, held: np.ndarray, delta: np.ndarray, alpha: float, support: np.ndarray) -> np.ndarray:
        """(N, 3) what the wind-up's extreme ``held + alpha delta`` changes of ``held`` once clipped, on the
        support (the refined method's reach for weights, R6 with B2)."""
        out = np.zeros_like(held)
        w = np.clip(held[support, 0] + alpha * delta[support, 0], 0.0, self.upper[support])
        out[support, 0] = w - held[support, 0]
        return out

    def size_gain(self, held: np.ndarray, delta: np.ndarray, support: np.ndarray, limit: float) -> float:
        """The largest gain whose clipped wind-up moves no channel of the support by more than ``limit``: a
        channel that would run into a bound before ``limit`` never binds; any other, ``limit / |delta_n|``."""
        h, d = held[support, 0], delta[support, 0]
        room = np.where(d > 0, self.upper[support] - h, h)  # how far each channel can go the way it is pushed
        binding = (np.abs(d) > 0) & (room > limit)
        return float((limit / np.abs(d[binding])).min()) if binding.any() else math.inf

    def finish_whole(self, out: np.ndarray, x_f_u: np.ndarray) -> None:
        """A frame of the paper's whole-face blend: channels in no component back to ``x_f_u``, the rest clipped."""
        out[self.still] = x_f_u[self.still]
        self.clip(out, self.moving)


RegionGains = tuple[tuple[str, float], ...]  # (region, K): its channels' weights times K (a model's settings)
MAX_REGION_GAIN = 10.0


def parse_region_gains(texts: list[str] | tuple[str, ...] | None) -> RegionGains:
    """``["mouth=1.5", "brows=0.8"]`` (``--gain REGION=K``, each region once) as ``(("mouth", 1.5), ...)``, or
    ValueError naming the text: a region of B1's (`offline.blendshapes.REGIONS`, or ``all``) and a gain in
    ``(0, MAX_REGION_GAIN]``."""
    from offline.blendshapes import REGIONS

    out: dict[str, float] = {}
    for text in texts or ():
        region, sep, value = str(text).partition("=")
        region = region.strip()
        try:
            k = float(value) if sep else math.nan
        except ValueError:
            k = math.nan
        if region not in REGIONS and region != "all":
            raise ValueError(f"--gain {text}: {region!r} is no region (regions: all, {', '.join(REGIONS)})")
        if not 0.0 < k <= MAX_REGION_GAIN:
            raise ValueError(f"--gain {text}: the gain must be a number in (0, {MAX_REGION_GAIN:g}], as REGION=K")
        if region in out:
            raise ValueError(f"--gain {text}: {region!r} is given twice")
        out[region] = k
    return tuple(out.items())


def gain_factors(names: list[str] | None, gains: RegionGains) -> np.ndarray | None:
    """Each channel's factor (N,) for these gains (a region's own, else ``all``'s; gaze and names of no region keep
    1: they are no expression), or None when every factor is 1."""
    from offline.blendshapes import canonical, region_of

    if not gains or names is None:
        return None
    table = dict(gains)
    out = np.ones(len(names))
    for n, name in enumerate(names):
        region = region_of(canonical(name) or name)
        if region is None or region == "gaze":
            continue
        out[n] = table.get(region, table.get("all", 1.0))
    return None if (out == 1.0).all() else out


def apply_gains(x: np.ndarray, factors: np.ndarray) -> None:
    """``--gain`` on weights ``x`` (T, N, 3) or (N, 3), in place: ``min(K w, max(1, w))`` (a gain never takes a
    weight past 1 that was not already; a missing sample stays missing)."""
    w = x[..., 0]
    np.minimum(w * factors, np.maximum(w, 1.0), out=w)

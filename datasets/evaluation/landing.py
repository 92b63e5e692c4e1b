"""Landings: does the lander touch down safely, how often, and what does each engine add?

A landing runs the onboard chain frame by frame down a descent: each frame's
:class:`~landsafe.fusion.pipeline.PipelineOutput` updates a world-fixed
:class:`~landsafe.fusion.temporal.SafetyMap`, and after every frame the
guidance (:func:`~landsafe.fusion.guidance.select_site`) picks the
footprint-sized site with the best accumulated safety inside the divert
envelope the lander can still reach (:meth:`DescentSpec.divert_reach_m
<landsafe.render.descent.DescentSpec.divert_reach_m>`, shrinking with
altitude), traded against the divert distance, with a margin for the
navigation error and the touchdown dispersion. Each frame narrows the
region around the previous target (tier 1), refines it (tier 2) and the
last frame commits (tier 3). Success means the true footprint at
touchdown is safe (:func:`~landsafe.terrain.truth.position_safety`).

Two ways to run it:

* **Monte Carlo at the decision level** (:func:`monte_carlo`): the rendered
  descents of a dataset split are reused. The frames were rendered along the
  planned path, so the views after a divert are those of the planned path;
  the navigation knowledge error at touchdown and the touchdown dispersion
  are drawn per landing (Gaussian, per axis) around the committed target.
  Every frame runs through the onboard chain once; the landings of one
  descent share its map and differ by their draws. It is valid only while the
  reused views still see the diverted target: on the ``landing`` recipe, where
  tier-1/2 diverts of tens of metres leave the reused tier-3 views (centred on
  the planned target), it commits on coarse evidence and falls 12-26 points
  below the closed loop (:func:`closed_loop_check` records whether they agree).
* **Closed loop** (:func:`closed_loop`): the descent is re-planned toward
  each new target (:meth:`Descent.retarget
  <landsafe.render.descent.Descent.retarget>`) and the following frames are
  rendered from the diverted trajectory, so what the sensors see depends on
  what was decided. It costs a render per frame, so it runs on a subset and
  is compared with the Monte Carlo on the same descents.

Baselines, on the same draws: ``none`` lands at the planned target (no hazard
avoidance), ``random`` at a site drawn uniformly in the first frame's divert
envelope, ``truth`` selects with the true safe-area map in place of the
onboard one (the upper bound the sensors and engines could reach).

Intervals: a landing's outcome depends on its descent's map, so landings are
not independent; the 95 % interval is a percentile bootstrap over descents
(whole descents resampled), beside the Wilson interval that would hold for
independent landings.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from statistics import NormalDist

import numpy as np

from landsafe.fusion.guidance import select_site
from landsafe.fusion.names import ENGINES
from landsafe.fusion.temporal import SafetyMap
from landsafe.render.descent import DescentSpec
from landsafe.terrain.config import ConfigError
from landsafe.terrain.grid import SafetyGrid
from landsafe.terrain.lander import LanderSpec
from landsafe.terrain.truth import position_safety

__all__ = [
    "LANDING_SCORES",
    "BASELINES",
    "LandingPolicy",
    "DescentRun",
    "query_grid",
    "truth_scores",
    "decide",
    "touchdowns",
    "success_interval",
    "wilson_interval",
]

#: Onboard scores a landing can be guided by (the engines and the decision fusions).
LANDING_SCORES = (*ENGINES, "min", "max", "avg", "veto", "learned", "ceiling")
#: Baselines: no hazard avoidance, a random reachable site, the true map (upper bound).
BASELINES = ("none", "random", "truth")
_Z95 = NormalDist().inv_cdf(0.975)
_NEAREST = 1e6  # a distance weight under which the nearest acceptable site wins


@dataclass(frozen=True)
class LandingPolicy:
    """Guidance and Monte Carlo parameters (metres).

    Attributes
    ----------
    nav_sigma_m : float or None
        Per-axis navigation knowledge error at touchdown; None = the descent
        spec's ``nav_position_sigma_m + nav_position_sigma_frac * h`` at the last
        frame's altitude ``h``.
    dispersion_sigma_m : float
        Per-axis touchdown dispersion of the guidance and control.
    margin_k : float
        The site margin is ``margin_k`` times the combined per-axis sigma (2.45
        sigma holds 95 % of a circular 2-D Gaussian); each decision uses the
        navigation sigma at its frame's altitude (wide at tier 1, about 1.2 m at
        150 m).
    tolerance : (float, float, float)
        Per tier 1, 2, 3: the guidance takes the site nearest the current target
        among those whose site safety is within the tier's tolerance of the best in
        the envelope. It diverts only as far as it must, so a lander keeps its
        target where the map finds nothing clearly better and the frames that
        follow still look there; the coarse area evidence of tiers 1-2 moves the
        target only for a clear gain, the resolved evidence of tier 3 for a small
        one.
    """

    nav_sigma_m: float | None = None
    dispersion_sigma_m: float = 0.5
    margin_k: float = 2.45
    tolerance: tuple = (0.2, 0.1, 0.05)

    def __post_init__(self):
        tol = tuple(self.tolerance) if isinstance(self.tolerance, (list, tuple)) else ()
        if len(tol) != 3 or not all(isinstance(t, (int, float)) and math.isfinite(t) and t >= 0
                                    for t in tol):
            raise ConfigError(f"landing.tolerance = {self.tolerance!r}: expected three finite "
                              "numbers >= 0 (tiers 1, 2, 3)")
        object.__setattr__(self, "tolerance", tuple(float(t) for t in tol))
        for k in ("dispersion_sigma_m", "margin_k"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"landing.{k} = {v!r}: expected a finite number >= 0")
        v = self.nav_sigma_m
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"landing.nav_sigma_m = {v!r}: expected a finite number >= 0 "
                              "or None")

    def nav_sigma(self, spec: DescentSpec, altitude_m: float) -> float:
        if self.nav_sigma_m is not None:
            return float(self.nav_sigma_m)
        return float(spec.nav_position_sigma_m + spec.nav_position_sigma_frac
                     * max(float(altitude_m), 0.0))

    def sigma(self, spec: DescentSpec, altitude_m: float) -> float:
        """Combined per-axis sigma of the touchdown point about the committed target."""
        return math.hypot(self.nav_sigma(spec, altitude_m), self.dispersion_sigma_m)

    def margin_m(self, spec: DescentSpec, altitude_m: float) -> float:
        return self.margin_k * self.sigma(spec, altitude_m)


@dataclass
class DescentRun:
    """What one descent decided: per guiding score, the target after every frame.

    Attributes
    ----------
    key : str
        ``terrain/descent``.
    planned : (2,) planned target, m.
    targets : {score: [(x, y) after frame 0, after frame 1, ...]}
    committed : {score: (x, y)}
    found : {score: [bool per frame]}: a site was found in the envelope.
    frames : [{"altitude_m", "tier", "reach_m", "margin_m", "nav_xy", "true_xy"}]
    temporal : {score: {tier: [(accumulated AUC, frame AUC)]}}
    """

    key: str
    planned: np.ndarray
    targets: dict = field(default_factory=dict)
    found: dict = field(default_factory=dict)
    frames: list = field(default_factory=list)
    temporal: dict = field(default_factory=dict)
    random_reach_m: float = 0.0
    map: SafetyMap | None = None
    terrain: object = None
    lander: LanderSpec | None = None
    spec: DescentSpec | None = None
    first_frame: dict = field(default_factory=dict)
    """``{sample id: (PipelineOutput, grid)}`` of the first frame (for the closed loop)."""
    landings: dict = field(default_factory=dict)
    """``{target name: {"touchdown": (n, 2), "safe": (n,) bool}}`` once drawn."""

    @property
    def committed(self) -> dict:
        return {k: np.asarray(v[-1], float) for k, v in self.targets.items()}


def query_grid(centre_xy, reach_m: float, margin_m: float, cell_m: float) -> SafetyGrid:
    """The grid the guidance reads: cells of ``cell_m`` covering the envelope and margin.

    Cells lie on the global power-of-two lattice of the frame grids (``x0``, ``y0``
    multiples of ``cell_m``), so the map is read at the resolution it holds.
    """
    half = float(reach_m) + float(margin_m) + float(cell_m)
    x0 = math.floor((centre_xy[0] - half) / cell_m) * cell_m
    y0 = math.floor((centre_xy[1] - half) / cell_m) * cell_m
    n = int(math.ceil(2 * half / cell_m)) + 1
    return SafetyGrid(x0=x0, y0=y0, cell=float(cell_m), nx=n, ny=n)


#: At most this many landing positions per cell axis for the true map (tier-1 cells).
TRUTH_POSITIONS_PER_AXIS = 8


def truth_scores(terrain, grid: SafetyGrid, lander: LanderSpec) -> np.ndarray:
    """The true map the ``truth`` baseline guides by: each cell's safe-area fraction.

    The positions are :func:`~landsafe.terrain.truth.ground_truth`'s lattice, ``m =
    ceil(cell / R_f)`` per axis at ``(k + 1/2) cell / m`` (the same fraction as the
    labels for cells up to ``8 R_f``), capped at :data:`TRUTH_POSITIONS_PER_AXIS`
    for larger cells, where it is a 64-position estimate: the guidance needs the
    ranking of coarse cells, not the labels' 0.02 standard error.
    """
    lander = LanderSpec.coerce(lander)
    m = int(min(max(1, math.ceil(grid.cell / (0.5 * lander.footprint_diameter_m) - 1e-9)),
                TRUTH_POSITIONS_PER_AXIS))
    off = (np.arange(m) + 0.5) * grid.cell / m
    x = (grid.x0 + np.arange(grid.nx)[:, None] * grid.cell + off[None, :]).ravel()
    y = (grid.y0 + np.arange(grid.ny)[:, None] * grid.cell + off[None, :]).ravel()
    xx, yy = np.meshgrid(x, y)
    safe = np.asarray(position_safety(terrain, xx, yy, lander)["safe"], float)
    return safe.reshape(grid.ny, m, grid.nx, m).mean(axis=(1, 3))


def decide(scores: np.ndarray, grid: SafetyGrid, current_xy, *, reach_m: float,
           margin_m: float, lander: LanderSpec, policy: LandingPolicy,
           tolerance: float | None = None, tier: int = 3):
    """One guidance decision: the new target ``(x, y)`` and whether a site was found.

    The best site safety in the envelope is found first; the new target is the
    site nearest ``current_xy`` whose safety is within the tier's
    ``policy.tolerance`` (or ``tolerance``: 0 for the exact true map) of it.
    """
    tol = policy.tolerance[int(tier) - 1] if tolerance is None else float(tolerance)
    kw = dict(position_xy=tuple(map(float, current_xy)), reach_m=float(reach_m),
              lander=lander, margin_m=float(margin_m))
    best = select_site(scores, grid, distance_weight=0.0, **kw)
    if not best.found:
        return np.asarray(current_xy, float), False
    site = select_site(scores, grid, distance_weight=_NEAREST,
                       min_score=best.score - tol, **kw)
    return np.array([site.x, site.y], float), True


def touchdowns(target_xy, sigma_m: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` touchdown points (n, 2) about a committed target, Gaussian per axis."""
    return np.asarray(target_xy, float)[None, :] + rng.normal(0.0, float(sigma_m), size=(n, 2))


def landing_outcomes(terrain, points: np.ndarray, lander: LanderSpec) -> np.ndarray:
    """True where the true footprint at each touchdown point (n, 2) is safe."""
    pts = np.asarray(points, float).reshape(-1, 2)
    return np.asarray(position_safety(terrain, pts[:, 0], pts[:, 1], lander)["safe"], bool)


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion (independent trials)."""
    if n <= 0:
        return (math.nan, math.nan)
    p = successes / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    lo, hi = max(0.0, centre - half), min(1.0, centre + half)
    # the interval holds p exactly; keep rounding from putting p outside at 0 or 1
    return (min(lo, p), max(hi, p))


def success_interval(outcomes_by_group: Sequence[np.ndarray], *, n_boot: int = 2000,
                     level: float = 0.95, seed: int = 0) -> dict:
    """Success rate with a percentile bootstrap over groups (descents) and Wilson.

    Parameters
    ----------
    outcomes_by_group : list of (n_g,) bool, one per descent.
    """
    groups = [np.asarray(g, bool) for g in outcomes_by_group if len(g)]
    if not groups:
        return {"success": math.nan, "n": 0, "ci": [math.nan, math.nan],
                "wilson": [math.nan, math.nan], "descents": 0}
    succ = np.array([g.sum() for g in groups], float)
    cnt = np.array([g.size for g in groups], float)
    rate = float(succ.sum() / cnt.sum())
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(groups), size=(n_boot, len(groups)))
    boot = succ[idx].sum(axis=1) / cnt[idx].sum(axis=1)
    a = (1.0 - level) / 2.0
    lo, hi = np.quantile(boot, [a, 1.0 - a])
    return {"success": rate, "n": int(cnt.sum()), "ci": [float(lo), float(hi)],
            "wilson": list(wilson_interval(int(succ.sum()), int(cnt.sum()))),
            "descents": len(groups)}


def random_sites(centre_xy, reach_m: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` sites uniform in the disc of ``reach_m`` about ``centre_xy`` (n, 2)."""
    r = float(reach_m) * np.sqrt(rng.uniform(size=n))
    a = rng.uniform(0.0, 2.0 * math.pi, size=n)
    return np.asarray(centre_xy, float)[None, :] + np.stack([r * np.cos(a), r * np.sin(a)], 1)


def committed_scores(safety_map: SafetyMap, grid: SafetyGrid) -> dict:
    """The map's scores on ``grid`` where it holds evidence at ``grid``'s resolution.

    A site is chosen only among cells some frame saw at the current frame's cell
    size or finer: tier 1 narrows the region on its coarse cells, tier 2 refines on
    finer ones and the last frames commit on what they resolved. Cells known only
    from coarser frames are NaN here (not known safe at this scale).
    """
    fine = safety_map.finest_cell(grid) <= grid.cell * (1.0 + 1e-9)
    return {k: np.where(fine, v, np.nan) for k, v in safety_map.scores(grid).items()}


def guide_step(run: DescentRun, safety_map: SafetyMap, *, terrain, spec: DescentSpec,
               altitude_m: float, cell_m: float, lander: LanderSpec, policy: LandingPolicy,
               scores: Sequence[str], truth: bool = True, tier: int = 3) -> None:
    """After a frame: every guiding score (and the true map) picks its next target."""
    reach = float(spec.divert_reach_m(altitude_m))
    margin = policy.margin_m(spec, altitude_m)
    names = list(scores) + (["truth"] if truth else [])
    for name in names:
        current = run.targets[name][-1] if run.targets.get(name) else run.planned
        grid = query_grid(current, reach, margin, cell_m)
        if name == "truth":
            s = truth_scores(terrain, grid, lander)
        else:
            s = committed_scores(safety_map, grid)[name]
        xy, ok = decide(s, grid, current, reach_m=reach, margin_m=margin, lander=lander,
                        policy=policy, tolerance=0.0 if name == "truth" else None, tier=tier)
        run.targets.setdefault(name, []).append(xy)
        run.found.setdefault(name, []).append(ok)
    run.frames[-1].update({"reach_m": reach, "margin_m": margin})


def _as_mapping(d) -> Mapping:
    return d if isinstance(d, Mapping) else {}


# -- the runs ------------------------------------------------------------------------


def descent_groups(samples) -> dict:
    """``{"terrain/descent": [samples, first frame first]}`` of dataset samples."""
    groups: dict = {}
    for s in samples:
        key = f"{s.meta.get('terrain')}/{s.meta.get('descent')}"
        groups.setdefault(key, []).append(s)
    for v in groups.values():
        v.sort(key=lambda s: (int(s.meta.get("frame", 0)), -float(s.meta.get("altitude_m", 0))))
    return groups


def descent_spec_of(sample) -> DescentSpec:
    """The recorded descent spec of a sample (defaults where the dataset predates a field)."""
    rec = _as_mapping(sample.meta.get("descent_spec"))
    return DescentSpec.from_mapping(dict(_as_mapping(rec.get("spec"))))


def planned_target_of(sample) -> np.ndarray:
    rec = _as_mapping(sample.meta.get("descent_spec"))
    t = rec.get("target")
    if not (isinstance(t, (list, tuple)) and len(t) == 2):
        raise ConfigError(f"{sample.path}: meta.json descent_spec.target = {t!r}: expected "
                          "[x, y] (m)")
    return np.asarray(t, float)


def _frame_auc_pair(acc: np.ndarray, alone: np.ndarray, safe: np.ndarray,
                    min_class: int) -> tuple[float, float] | None:
    """(accumulated AUC, frame-alone AUC) over the cells both scored, or None."""
    from landsafe.datasets.evaluation.metrics import roc_auc

    ok = np.isfinite(acc) & np.isfinite(alone)
    y = np.asarray(safe, bool)[ok]
    if min(int(y.sum()), int((~y).sum())) < min_class:
        return None
    return float(roc_auc(acc[ok], y)), float(roc_auc(alone[ok], y))


def run_descent(frames, pipeline, *, terrain, lander: LanderSpec, policy: LandingPolicy,
                scores: Sequence[str], min_class: int = 10, truth: bool = True,
                outputs: dict | None = None) -> DescentRun:
    """Decision-level run of one rendered descent (its dataset samples, in frame order).

    Each frame goes through ``pipeline`` once (``outputs`` caches them by sample id),
    updates the map, and every guiding score decides its next target. The temporal
    gain is recorded per frame: the accumulated map read on the frame's own grid
    against the frame's scores alone, on the cells both scored, against the frame's
    pose-consistent targets.
    """
    from landsafe.datasets.evaluation.results import sample_targets

    first = frames[0]
    spec = descent_spec_of(first)
    run = DescentRun(key=f"{first.meta.get('terrain')}/{first.meta.get('descent')}",
                     planned=planned_target_of(first))
    run.random_reach_m = float(spec.divert_reach_m(float(first.meta.get("altitude_m", 0.0))))
    safety_map = SafetyMap.from_pipeline(pipeline)
    for s in frames:
        obs, meta, grid, lander_s = s.onboard_inputs()
        out = None if outputs is None else outputs.get(s.id)
        if out is None:
            out = pipeline.run(obs, meta, grid, lander_s)
            if outputs is not None:
                outputs[s.id] = out
        safety_map.update(out, grid, time_s=float(meta.get("time", 0.0)))
        acc = safety_map.scores(grid)
        targets = sample_targets(s).get("pose")
        if targets is not None:
            for name in scores:
                pair = _frame_auc_pair(acc[name], out.scores[name], targets["safe"], min_class)
                if pair is not None:
                    run.temporal.setdefault(name, {}).setdefault(int(out.tier), []).append(pair)
        true_pose = np.asarray((s.truth or {}).get("pose", np.eye(4)), float)
        nav_pose = np.asarray(meta["nav_pose"], float)
        run.frames.append({"sample": s.id, "altitude_m": float(s.meta.get("altitude_m", 0.0)),
                           "tier": int(out.tier), "cell_m": float(grid.cell),
                           "nav_xy": nav_pose[:2, 3].tolist(),
                           "true_xy": true_pose[:2, 3].tolist()})
        guide_step(run, safety_map, terrain=terrain, spec=spec,
                   altitude_m=float(s.meta.get("altitude_m", 0.0)), cell_m=float(grid.cell),
                   lander=lander, policy=policy, scores=scores, truth=truth, tier=int(out.tier))
    run.map, run.terrain, run.lander, run.spec = safety_map, terrain, lander, spec
    return run


def draw_landings(run: DescentRun, *, terrain, spec: DescentSpec, lander: LanderSpec,
                  policy: LandingPolicy, n: int, rng: np.random.Generator) -> dict:
    """Touchdowns and outcomes of ``n`` landings of one descent for every target.

    The same error draws (common random numbers) serve every guiding score and the
    baselines, so their differences are not draw noise.
    """
    alt = run.frames[-1]["altitude_m"] if run.frames else 0.0
    sigma = policy.sigma(spec, alt)
    err = rng.normal(0.0, sigma, size=(n, 2))
    out = {}
    sites = {name: np.asarray(xy, float)[None, :] for name, xy in run.committed.items()}
    sites["none"] = run.planned[None, :]
    sites["random"] = random_sites(run.planned, run.random_reach_m, n, rng)
    names = list(sites)
    pts = np.concatenate([sites[k] + err for k in names])  # one truth call for all targets
    safe = landing_outcomes(terrain, pts, lander).reshape(len(names), n)
    for k, name in enumerate(names):
        out[name] = {"touchdown": pts[k * n:(k + 1) * n], "safe": safe[k]}
    return out


def closed_loop(recipe, terrain_index: int, descent_index: int, pipeline, *, score: str,
                policy: LandingPolicy, rendered: Mapping | None = None) -> DescentRun:
    """One closed-loop descent: render, assess, map, decide, re-plan, frame after frame.

    The descent is the one the dataset builder renders for ``(terrain_index,
    descent_index)`` (same terrain, seeds, sun and schedule); after every frame
    the target chosen by ``score`` re-plans the trajectory
    (:meth:`~landsafe.render.descent.Descent.retarget`) and the next frame is
    rendered from the diverted path. Only ``score`` guides; the recorded
    committed target is ``run.targets[score][-1]``. ``rendered`` maps sample ids to
    ``(PipelineOutput, grid)`` of the dataset's own frames: frames flown before any
    re-plan are those frames exactly and are taken from there.
    """
    from landsafe.datasets.plan import plan_samples
    from landsafe.datasets.renderer import MitsubaRenderer
    from landsafe.datasets.sampling import draw_sun
    from landsafe.render import Sun, frame_grid
    from landsafe.render.render import render_frame

    tasks = [t for t in plan_samples(recipe)
             if t.terrain == terrain_index and t.descent == descent_index]
    if not tasks:
        raise ConfigError(f"closed loop: recipe {recipe.name!r} has no descent "
                          f"{descent_index} over terrain {terrain_index}")
    renderer = MitsubaRenderer(recipe)
    terrain = renderer.terrain(tasks[0])
    descent = renderer.descent(tasks[0], terrain)
    lander = renderer.lander
    sun = Sun(*draw_sun(recipe, tasks[0]))
    spec = descent.spec
    run = DescentRun(key=f"t{terrain_index:04d}/{descent_index}",
                     planned=np.asarray(descent.target, float))
    run.random_reach_m = float(spec.divert_reach_m(tasks[0].altitude_m))
    safety_map = SafetyMap.from_pipeline(pipeline)
    for task in tasks:
        frame = descent.frames[task.frame]
        stored = (rendered or {}).get(task.sample_id)
        if stored is not None and not descent.retargets:
            # nothing decided yet: the frame is the dataset's, rendered from the same pose
            # with the same seeds, so its stored output is reused instead of re-rendered
            out, grid = stored
        else:
            obs = render_frame(terrain, frame, renderer.rig, sun,
                               seed=task.stream("frame").sequence)
            grid = frame_grid(obs.meta, cells=recipe.grid.cells)
            out = pipeline.run(obs.onboard(), obs.meta, grid, lander)
        safety_map.update(out, grid, time_s=float(frame.time))
        run.frames.append({"sample": task.sample_id, "altitude_m": float(frame.altitude),
                           "tier": int(out.tier), "cell_m": float(grid.cell),
                           "nav_xy": np.asarray(frame.nav_pose)[:2, 3].tolist(),
                           "true_xy": np.asarray(frame.pose)[:2, 3].tolist()})
        guide_step(run, safety_map, terrain=terrain, spec=spec, altitude_m=float(frame.altitude),
                   cell_m=float(grid.cell), lander=lander, policy=policy, scores=[score],
                   truth=False, tier=int(out.tier))
        descent.retarget(float(frame.time), tuple(run.targets[score][-1]))
    run.map, run.terrain, run.lander, run.spec = safety_map, terrain, lander, spec
    return run


def _temporal_summary(runs: Sequence[DescentRun], scores: Sequence[str]) -> dict:
    """Per score and tier: mean within-frame AUC of the accumulated map and of the frame alone."""
    out: dict = {}
    for name in scores:
        by_tier: dict = {}
        for run in runs:
            for tier, pairs in run.temporal.get(name, {}).items():
                by_tier.setdefault(tier, []).extend(pairs)
        entry = {}
        for tier in sorted(by_tier):
            a = np.array(by_tier[tier], float)
            entry[str(tier)] = {"accumulated": float(a[:, 0].mean()),
                                "frame": float(a[:, 1].mean()),
                                "gain": float((a[:, 0] - a[:, 1]).mean()),
                                "frames": int(len(a)),
                                "frames_better": int((a[:, 0] > a[:, 1] + 1e-12).sum())}
        out[name] = entry
    return out


def monte_carlo(dataset_dir, model_path, *, landings: int = 1000, split: str = "test",
                scores: Sequence[str] | None = None, policy: LandingPolicy | None = None,
                seed: int = 0, progress: bool = True, n_boot: int = 2000) -> dict:
    """Decision-level Monte Carlo landings over the rendered descents of ``split``.

    Returns
    -------
    dict with ``summary`` (JSON-able: success per guiding score and baseline with
    intervals, temporal gain, timings, configuration) and ``runs`` (the
    :class:`DescentRun` of each descent, with ``landings``: touchdowns and outcomes).
    """
    import time

    from landsafe.datasets.evaluation.evaluate import model_feature_sets
    from landsafe.datasets.evaluation.figure_set import terrain_of
    from landsafe.datasets.progress import progress_bar
    from landsafe.datasets.reader import open_dataset
    from landsafe.fusion.model import load_model
    from landsafe.terrain.config import LandsafeError

    policy = policy or LandingPolicy()
    scores = tuple(scores or LANDING_SCORES)
    bad = [s for s in scores if s not in LANDING_SCORES]
    if bad:
        raise ConfigError(f"--engine {bad[0]!r}: expected one of {', '.join(LANDING_SCORES)}")
    if int(landings) < 1:
        raise ConfigError(f"landings = {landings!r}: expected an integer >= 1")
    ds = open_dataset(dataset_dir)
    groups = descent_groups(ds.split(split))
    if not groups:
        raise LandsafeError(f"{dataset_dir}: the {split} split is empty; nothing to land on")
    model = load_model(model_path)
    pipeline = next(iter(model_feature_sets(model).values()))["pipeline"]
    per = int(math.ceil(int(landings) / len(groups)))
    notes: list[str] = []
    runs, timings = [], {"pipeline_and_map_s": 0.0, "landings_s": 0.0}
    t_all = time.perf_counter()
    with progress_bar(progress) as bar:
        task = bar.add_task(f"{split}: landings over {len(groups)} descents", total=len(groups))
        for k, (key, frames) in enumerate(sorted(groups.items())):
            terrain = terrain_of(frames[0], notes)
            if terrain is None:
                raise LandsafeError(f"{dataset_dir}: descent {key} records no procedural "
                                    "terrain to judge touchdowns on ({})".format(notes[-1]))
            lander = frames[0].lander
            t = time.perf_counter()
            outputs: dict = {}
            run = run_descent(frames, pipeline, terrain=terrain, lander=lander, policy=policy,
                              scores=scores, outputs=outputs)
            first = frames[0]
            run.first_frame = {first.id: (outputs[first.id], first.grid)}
            timings["pipeline_and_map_s"] += time.perf_counter() - t
            t = time.perf_counter()
            rng = np.random.default_rng([int(seed), k])
            run.landings = draw_landings(run, terrain=terrain, spec=descent_spec_of(frames[0]),
                                         lander=lander, policy=policy, n=per, rng=rng)
            timings["landings_s"] += time.perf_counter() - t
            runs.append(run)
            bar.advance(task)
    timings["total_s"] = time.perf_counter() - t_all
    n_total = per * len(runs)
    timings["landings_per_s"] = n_total / max(timings["total_s"], 1e-9)
    timings["decision_landings_per_s"] = n_total / max(timings["landings_s"], 1e-9)
    names = [*scores, *BASELINES]
    success = {name: success_interval([r.landings[name]["safe"] for r in runs],
                                      n_boot=n_boot, seed=seed) for name in names}
    summary = {
        "dataset": str(dataset_dir), "model": str(model_path), "split": split,
        "descents": len(runs), "landings_per_descent": per, "landings": n_total,
        "policy": {k: getattr(policy, k) for k in ("nav_sigma_m", "dispersion_sigma_m",
                                                     "margin_k", "tolerance")},
        "success": success,
        "found_site_share": {name: float(np.mean([r.found[name][-1] for r in runs]))
                             for name in (*scores, "truth")},
        "temporal": _temporal_summary(runs, scores),
        "timings": timings,
        "notes": notes,
    }
    return {"summary": summary, "runs": runs}


def closed_loop_check(dataset_dir, model_path, result: dict, *, descents: int,
                      scores: Sequence[str], policy: LandingPolicy | None = None,
                      seed: int = 0, progress: bool = True, n_boot: int = 2000) -> dict:
    """Closed-loop runs (rendered after every divert) on the first ``descents`` descents.

    Each closed-loop descent draws its landings with the generator the Monte Carlo
    used for that descent (same draws, common random numbers), and its success is
    set beside the Monte Carlo's on the same descents.
    """
    import time

    from landsafe.datasets.evaluation.evaluate import model_feature_sets
    from landsafe.datasets.progress import progress_bar
    from landsafe.datasets.reader import open_dataset
    from landsafe.fusion.model import load_model

    policy = policy or LandingPolicy()
    ds = open_dataset(dataset_dir)
    recipe = ds.recipe
    pipeline = next(iter(model_feature_sets(load_model(model_path)).values()))["pipeline"]
    runs = sorted(result["runs"], key=lambda r: r.key)[:int(descents)]
    keys = sorted(r.key for r in result["runs"])
    per = int(result["summary"]["landings_per_descent"])
    by_score: dict = {}
    t0 = time.perf_counter()
    cl_runs: list = []
    with progress_bar(progress) as bar:
        task = bar.add_task("closed loop: render, assess, divert", total=len(runs) * len(scores))
        for run in runs:
            terrain_id, descent = run.key.split("/")
            k = keys.index(run.key)
            for name in scores:
                cl = closed_loop(recipe, int(terrain_id.lstrip("t")), int(descent), pipeline,
                                 score=name, policy=policy,
                                 rendered=run.first_frame)
                rng = np.random.default_rng([int(seed), k])
                alt = cl.frames[-1]["altitude_m"]
                err = rng.normal(0.0, policy.sigma(cl.spec, alt), size=(per, 2))
                pts = np.asarray(cl.targets[name][-1], float)[None, :] + err
                safe = landing_outcomes(cl.terrain, pts, cl.lander)
                cl.landings = {name: {"touchdown": pts, "safe": safe},
                               **{b: run.landings[b] for b in BASELINES}}
                cl_runs.append(cl)
                e = by_score.setdefault(name, {"closed_loop": [], "monte_carlo": [],
                                               "divert_m": []})
                e["closed_loop"].append(safe)
                e["monte_carlo"].append(run.landings[name]["safe"])
                e["divert_m"].append(float(np.hypot(*(np.asarray(cl.targets[name][-1])
                                                      - cl.planned))))
                bar.advance(task)
    out = {"descents": len(runs), "seconds": time.perf_counter() - t0, "by_score": {},
           "baselines": {b: success_interval([r.landings[b]["safe"] for r in runs],
                                             n_boot=n_boot, seed=seed) for b in BASELINES}}
    for name, e in by_score.items():
        c = success_interval(e["closed_loop"], n_boot=n_boot, seed=seed)
        m = success_interval(e["monte_carlo"], n_boot=n_boot, seed=seed)
        out["by_score"][name] = {
            "closed_loop": c, "monte_carlo": m,
            # "the same success within the interval": each inside the other's interval
            "agrees": bool(c["ci"][0] <= m["success"] <= c["ci"][1]
                           and m["ci"][0] <= c["success"] <= m["ci"][1]),
            "mean_divert_m": float(np.mean(e["divert_m"]))}
    out["runs"] = cl_runs  # DescentRun objects; land() moves them out of the summary
    out["note"] = (f"Closed loop: the first {len(runs)} test descents flown again with every "
                   "frame rendered from the trajectory re-planned toward the latest target; "
                   "the same touchdown error draws as the Monte Carlo's for each descent.")
    return out


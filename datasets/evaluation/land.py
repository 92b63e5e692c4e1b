"""``landsafe land``: build and train when given a recipe, fly the landings, write the results.

The runs themselves are in :mod:`~landsafe.datasets.evaluation.landing`, the files
and figures in :mod:`~landsafe.datasets.evaluation.landing_report`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from landsafe.datasets.evaluation.landing import (
    LANDING_SCORES,
    LandingPolicy,
    closed_loop_check,
    monte_carlo,
)
from landsafe.datasets.evaluation.landing_report import write_landing
from landsafe.terrain.config import ConfigError

__all__ = ["is_dataset", "land", "summary_lines"]


def is_dataset(source) -> bool:
    """Whether ``source`` is a dataset folder (else ``land`` reads it as a recipe)."""
    src = Path(str(source))
    return (src / "manifest.jsonl").is_file() or (src / "recipe.toml").is_file()


def land(source, out_dir, *, model=None, scores: Sequence[str] | None = None,
         landings: int = 1000, split: str = "test", policy: LandingPolicy | None = None,
         closed_loop_descents: int = 0, closed_loop_scores: Sequence[str] = ("veto",),
         workers: int = 2, seed: int = 0, figures: bool = True,
         progress: bool = True, overrides: Sequence[str] = (),
         check_resources: bool = True) -> dict:
    """``landsafe land``: Monte Carlo landings (and closed-loop checks) on a dataset.

    ``source`` is a dataset folder, or a recipe (shipped name or TOML path): the
    dataset is then built into ``OUT/dataset`` (resumable), with the recipe's
    ``overrides`` (``--set KEY=VALUE``) applied, and, without ``model``, the model
    trained into ``OUT/model.json``. ``check_resources=False`` (``--ignore-resources``)
    builds even beyond the estimated memory and disk (:func:`~landsafe.datasets.build.build`).
    """
    out_dir = Path(out_dir)
    guiding = tuple(scores or LANDING_SCORES)
    bad = [s for s in closed_loop_scores if s not in guiding]
    if closed_loop_descents and bad:
        raise ConfigError(f"--closed-loop-engine {bad[0]!r}: expected one of the guiding "
                          f"scores of this run ({', '.join(guiding)})")
    if is_dataset(source):
        if overrides:
            raise ConfigError(f"--set {overrides[0]}: {source} is a dataset folder; "
                              "overrides apply to a recipe (build the dataset with them)")
        dataset = Path(str(source))
    else:
        from landsafe.datasets.build import build
        from landsafe.datasets.recipe import load_recipe

        recipe = load_recipe(str(source), overrides=overrides)
        dataset = out_dir / "dataset"
        report = build(recipe, dataset, workers=workers, show_progress=progress,
                       check_resources=check_resources)
        if report.failed:
            raise ConfigError(f"{dataset}: {report.failed} samples failed to render; see the "
                              "build output")
    if model is None:
        from landsafe.datasets.evaluation.train import train

        model = out_dir / "model.json"
        if not Path(model).is_file():
            out_dir.mkdir(parents=True, exist_ok=True)
            train(dataset, model, progress=progress)
    result = monte_carlo(dataset, model, landings=landings, split=split, scores=scores,
                         policy=policy, seed=seed, progress=progress)
    if closed_loop_descents:
        cl = closed_loop_check(
            dataset, model, result, descents=closed_loop_descents, scores=closed_loop_scores,
            policy=policy, seed=seed, progress=progress)
        result["closed_loop_runs"] = cl.pop("runs")
        result["summary"]["closed_loop"] = cl
    written = write_landing(out_dir, result, figures=figures)
    result["written"] = written
    return result


def summary_lines(summary: dict) -> list[str]:
    """The printable landing-success table of a run."""
    lines = [f"{summary['landings']} landings over {summary['descents']} descents "
             f"({summary['split']} split); success = true footprint at touchdown safe"]
    for name, e in summary["success"].items():
        lines.append(f"  {name:<11s} {100 * e['success']:6.1f} %  95 % CI "
                     f"[{100 * e['ci'][0]:.1f}, {100 * e['ci'][1]:.1f}] (descents)")
    cl = summary.get("closed_loop")
    if cl:
        for name, e in cl["by_score"].items():
            c, m = e["closed_loop"], e["monte_carlo"]
            lines.append(f"  closed loop {name}: {100 * c['success']:.1f} % "
                         f"[{100 * c['ci'][0]:.1f}, {100 * c['ci'][1]:.1f}] against Monte Carlo "
                         f"{100 * m['success']:.1f} % on the same {c['descents']} descents")
    t = summary.get("timings", {})
    if t:
        lines.append(f"  {t.get('landings_per_s', 0):.1f} landings/s overall "
                     f"({t.get('total_s', 0):.0f} s, onboard chain included)")
    return lines

"""The paper's qualitative claims, checked against the numbers of an evaluation.

:func:`check_claims` turns a ``metrics.json`` dict into one statement per
qualitative claim of the paper (sections 4-6) with a verdict (``supported``,
``partly supported``, ``not supported`` or ``undetermined``) and the numbers
behind it. The report (:mod:`landsafe.datasets.evaluation.report`) prints them.
"""

from __future__ import annotations

import math

from landsafe.fusion.names import ENGINES, FUSIONS, TIER_KEYS

__all__ = ["check_claims", "chance_findings", "lookup", "as_number"]


def lookup(d: dict | None, dotted: str):
    """``d["a"]["b"]`` for ``"a.b"``; None when any part is missing."""
    for part in dotted.split("."):
        if not isinstance(d, dict) or part not in d:
            return None
        d = d[part]
    return d


def as_number(v) -> float:
    """A JSON number as float; NaN for null, booleans and anything else."""
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _tiers_with(m: dict, engines, key) -> list[str]:
    return [t for t in TIER_KEYS
            if all(math.isfinite(as_number(lookup(m["engines"], f"{e}.{t}.{key}")))
                   for e in engines)]


def _verdict(flags: list[bool]) -> str:
    if not flags:
        return "undetermined"
    if all(flags):
        return "supported"
    return "partly supported" if any(flags) else "not supported"


def _claim(cid, claim, verdict, evidence, numbers):
    return {"id": cid, "claim": claim, "verdict": verdict, "evidence": evidence,
            "numbers": numbers}


def _claim_fuzzy_moderate(m):
    tiers = _tiers_with(m, ENGINES, "moderate_share")
    flags, parts, nums = [], [], {}
    for t in tiers:
        v = {e: as_number(m["engines"][e][t]["moderate_share"]) for e in ENGINES}
        nums[t] = v
        flags.append(v["fuzzy"] > max(v["bayes"], v["evidential"]))
        parts.append(f"tier {t}: fuzzy {v['fuzzy']:.1%}, Bayes {v['bayes']:.1%}, "
                     f"evidential {v['evidential']:.1%}")
    return _claim("fuzzy_moderate",
                  "Fuzzy reasoning gives more moderate scores (more cells in 0.25-0.75) "
                  "than the probabilistic and evidential engines (Fig. 3).",
                  _verdict(flags), "share of observed test cells in the moderate bands: "
                  + "; ".join(parts) if parts else "no tier with all three engines scored", nums)


def _claim_bayes_contrast(m):
    tiers = _tiers_with(m, ENGINES, "contrast")
    flags, parts, nums = [], [], {}
    for t in tiers:
        v = {e: as_number(m["engines"][e][t]["contrast"]) for e in ENGINES}
        ext = {e: 1 - as_number(m["engines"][e][t].get("moderate_share")) for e in ENGINES}
        nums[t] = {"contrast": v, "extreme_share": ext}
        flags.append(v["bayes"] > max(v["fuzzy"], v["evidential"]))
        parts.append(f"tier {t}: mean |2s-1| Bayes {v['bayes']:.3f}, fuzzy {v['fuzzy']:.3f}, "
                     f"evidential {v['evidential']:.3f} (highly safe/unsafe share Bayes "
                     f"{ext['bayes']:.1%})")
    return _claim("bayes_contrast",
                  "Probabilistic reasoning gives more contrast: most cells highly unsafe or "
                  "highly safe (Fig. 4).",
                  _verdict(flags), "; ".join(parts) or "no tier with all engines scored", nums)


def _claim_evidential_agreement(m):
    agree = m.get("agreement") or {}
    flags, parts, nums = [], [], {}
    for t in TIER_KEYS:
        a = agree.get(t)
        if not a:
            continue
        ca, cd = as_number(a.get("certainty_agree")), as_number(a.get("certainty_disagree"))
        rho = as_number(a.get("spearman_conflict_certainty"))
        n_a, n_d = a.get("n_agree") or 0, a.get("n_disagree") or 0
        sides = math.isfinite(ca) and math.isfinite(cd) and min(n_a, n_d) >= 10
        if not sides and not math.isfinite(rho):
            continue
        nums[t] = a
        ok = []
        text = f"tier {t}:"
        if sides:
            ok.append(ca > cd)
            text += (f" certainty |2s-1| {ca:.3f} where the sensors' claims agree ({n_a} cells) "
                     f"vs {cd:.3f} where they contradict ({n_d} cells);")
        if math.isfinite(rho):
            ok.append(rho < 0)
            low = as_number(a.get("certainty_low_conflict"))
            high = as_number(a.get("certainty_high_conflict"))
            text += (f" rank correlation of Dempster's conflict K with certainty {rho:+.3f} "
                     f"(certainty {low:.3f} in the lowest third of K, {high:.3f} in the "
                     "highest)")
        flags.append(all(ok))
        parts.append(text)
    return _claim("evidential_agreement",
                  "Evidential certainty follows sensor agreement: agreeing sensors raise "
                  "certainty, disagreeing ones lower it (Fig. 5).",
                  _verdict(flags),
                  "; ".join(parts) or "needs tiers with two or more sensors that both had an "
                  "opinion (tier 1 has the radar only)", nums)


def _fusion_numbers(m, t):
    out = {}
    for e in ("min", "avg", "max"):
        d = m["engines"][e][t]
        fs, ts = as_number(d.get("false_safe_rate")), as_number(d.get("true_safe_rate"))
        out[e] = {"false_safe_rate": fs, "true_safe_rate": ts,
                  "mean_score": as_number(d.get("mean_score")),
                  "balanced_accuracy": 0.5 * (ts + 1 - fs)}
    return out


def _claims_fusion(m):
    tiers = _tiers_with(m, ("min", "avg", "max"), "false_safe_rate")
    cons, aggr, bal = [], [], []
    pc, pa, pb, nums = [], [], [], {}
    for t in tiers:
        v = _fusion_numbers(m, t)
        nums[t] = v
        mn, av, mx = v["min"], v["avg"], v["max"]
        cons.append(mn["false_safe_rate"] <= min(av["false_safe_rate"], mx["false_safe_rate"])
                    and mn["true_safe_rate"] <= av["true_safe_rate"])
        aggr.append(mx["false_safe_rate"] >= max(av["false_safe_rate"], mn["false_safe_rate"])
                    and mx["true_safe_rate"] >= av["true_safe_rate"])
        between = mn["false_safe_rate"] <= av["false_safe_rate"] <= mx["false_safe_rate"]
        best_ba = av["balanced_accuracy"] >= max(mn["balanced_accuracy"],
                                                 mx["balanced_accuracy"]) - 1e-12
        bal.append(between and best_ba)
        pc.append(f"tier {t}: false-safe min {mn['false_safe_rate']:.3f} / avg "
                  f"{av['false_safe_rate']:.3f} / max {mx['false_safe_rate']:.3f}, safe area "
                  f"kept at 0.5 min {mn['true_safe_rate']:.3f} / avg {av['true_safe_rate']:.3f}"
                  f" / max {mx['true_safe_rate']:.3f}")
        pa.append(pc[-1])
        pb.append(f"tier {t}: balanced accuracy at 0.5 min {mn['balanced_accuracy']:.3f}, avg "
                  f"{av['balanced_accuracy']:.3f}, max {mx['balanced_accuracy']:.3f}")
    note = (" Min ≤ avg ≤ max holds cell by cell by construction (Eqs. 16-18), so the "
            "ordering itself is guaranteed; the numbers show its price in safe area.")
    return [
        _claim("min_conservative", "Minimum decision fusion is conservative (Eq. 16): fewest "
               "false-safe cells, least safe area.", _verdict(cons), "; ".join(pc) + note, nums),
        _claim("max_aggressive", "Maximum decision fusion is aggressive (Eq. 17): most "
               "false-safe cells, most safe area.", _verdict(aggr), "; ".join(pa) + note, nums),
        _claim("avg_balanced", "Weighted-average decision fusion is balanced (Eq. 18): between "
               "min and max and the best trade-off of the three (balanced accuracy at 0.5).",
               _verdict(bal), "; ".join(pb), nums),
    ]


def _claim_evidential_failure(m):
    ef = m.get("evidential_fault") or {}
    flags, parts, nums = [], [], {}
    for sensor, by_tier in sorted(ef.items()):
        for t, d in sorted(by_tier.items()):
            ds = as_number(d.get("mean_score_shift"))
            dth = as_number(d.get("m_theta_change"))
            flip = as_number(d.get("frac_safe_to_unsafe"))
            if not (math.isfinite(ds) and math.isfinite(dth)):
                continue
            nums.setdefault(sensor, {})[t] = d
            other = d.get("other_engines_score_shift", {})
            diff = as_number(d.get("max_abs_diff_vs_sensor_absent"))
            # unknown, not unsafe: ignorance grows and the score is what the remaining sensors
            # say on their own (a vacuous mass changes nothing in Dempster's rule); without
            # that layer: no more than 5 % of the safe-scored cells turn unsafe
            flags.append(dth >= -1e-9 and (diff <= 1e-6 if math.isfinite(diff) else
                                           (not math.isfinite(flip) or flip <= 0.05)))
            others = ", ".join(f"{k} {v:+.3f}" for k, v in other.items()
                               if isinstance(v, (int, float)))
            parts.append(f"{sensor} failed, tier {t}: evidential mean score {ds:+.3f}, "
                         f"m(Θ) {dth:+.3f}, "
                         + (f"{flip:.1%} of safe-scored cells turned unsafe" if
                            math.isfinite(flip) else "no cell was scored safe before")
                         + (f"; score vs the sensor left out: max |diff| {diff:.2g}"
                            if math.isfinite(diff) else "")
                         + (f" (other engines' mean shift: {others})" if others else ""))
    return _claim("evidential_failure_unknown",
                  "A failed sensor makes the evidential engine's assessment unknown, not unsafe "
                  "(section 4): m(Θ) rises, scores do not drop toward unsafe.",
                  _verdict(flags), "; ".join(parts) or "no sensor-failure run", nums)


def _claim_fusion_beats_engines(m):
    have = m.get("engines") or {}
    engines = [e for e in ENGINES if e in have]
    fusions = [e for e in FUSIONS if e in have]
    tiers = _tiers_with(m, engines + fusions, "roc_auc") if engines and fusions else []
    flags, parts, nums = [], [], {}
    for t in tiers:
        se = {e: as_number(m["engines"][e][t]["roc_auc"]) for e in engines}
        fu = {e: as_number(m["engines"][e][t]["roc_auc"]) for e in fusions}
        be, bf = max(se, key=se.get), max(fu, key=fu.get)
        nums[t] = {"best_engine": be, "best_engine_auc": se[be], "best_fusion": bf,
                   "best_fusion_auc": fu[bf]}
        flags.append(fu[bf] > se[be])
        parts.append(f"tier {t}: best fusion {bf} AUC {fu[bf]:.3f} vs best engine {be} "
                     f"{se[be]:.3f}")
    return _claim("fusion_beats_best_engine",
                  "Decision fusion gives a more definitive decision than any single engine "
                  "(section 6): the best fusion's ROC-AUC beats the best engine's.",
                  _verdict(flags), "; ".join(parts) or "no tier with every engine scored", nums)


def _fmt_ci(d: dict) -> str:
    ci = d.get("auc_ci95") or [None, None]
    lo, hi = as_number(ci[0]), as_number(ci[1])
    return f"[{lo:.3f}, {hi:.3f}]" if math.isfinite(lo) and math.isfinite(hi) else "[—]"


def chance_findings(metrics: dict, *, label_set: str = "pose") -> list[dict]:
    """Every (feature set, tier, score) whose headline AUC is at or below chance.

    At or below chance: the mean within-frame AUC is <= 0.5 or its 95 % interval
    over test terrains reaches down to 0.5 (it includes or lies below chance).

    Returns
    -------
    list of dict
        ``feature_set, tier, score, auc, auc_ci95, text`` (``text`` a plain sentence).
    """
    out = []
    for fs, by_ls in (metrics.get("headline") or {}).items():
        for t, by_score in sorted((by_ls.get(label_set) or {}).items()):
            for e, d in by_score.items():
                auc = as_number(d.get("auc"))
                if not math.isfinite(auc) or not d.get("at_or_below_chance"):
                    continue
                below = auc <= 0.5 or as_number((d.get("auc_ci95") or [math.nan])[1]) < 0.5
                out.append({"feature_set": fs, "tier": t, "score": e, "auc": auc,
                            "auc_ci95": d.get("auc_ci95"),
                            "text": f"tier {t}, {e} ({fs} features): mean within-frame AUC "
                                    f"{auc:.3f} {_fmt_ci(d)} is "
                                    + ("below chance" if below else
                                       "not distinguishable from chance (its interval "
                                       "includes 0.5)")})
    return out


def _claim_above_chance(m):
    found = chance_findings(m)
    scored = [(fs, t, e) for fs, by_ls in (m.get("headline") or {}).items()
              for t, by_score in (by_ls.get("pose") or {}).items()
              for e, d in by_score.items() if math.isfinite(as_number(d.get("auc")))]
    if not scored:
        verdict = "undetermined"
    elif not found:
        verdict = "supported"
    else:
        verdict = "not supported" if len(found) == len(scored) else "partly supported"
    evidence = ("; ".join(f["text"] for f in found) if found else
                f"all {len(scored)} headline AUC intervals lie above 0.5" if scored else
                "no headline AUC (metrics.json has no 'headline' table)")
    return _claim("above_chance",
                  "Every engine and fusion finds unsafe cells better than chance in every tier "
                  "(mean within-frame AUC, 95 % interval over test terrains above 0.5).",
                  verdict, evidence, {"at_or_below_chance": found, "n_scored": len(scored)})


def check_claims(metrics: dict) -> list[dict]:
    """One statement per qualitative claim of the paper, with a verdict and its numbers.

    Parameters
    ----------
    metrics : dict
        The contents of ``metrics.json`` (``engines`` is required; ``agreement`` and
        ``evidential_fault`` feed the evidential claims when present).

    Returns
    -------
    list of dict
        ``id, claim, verdict, evidence, numbers``.
    """
    return [
        _claim_fuzzy_moderate(metrics),
        _claim_bayes_contrast(metrics),
        _claim_evidential_agreement(metrics),
        *_claims_fusion(metrics),
        _claim_evidential_failure(metrics),
        _claim_fusion_beats_engines(metrics),
        _claim_above_chance(metrics),
    ]

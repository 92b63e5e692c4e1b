"""Helpers shared by the evaluation tests."""

from html.parser import HTMLParser


class _Imgs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.srcs = []

    def handle_starttag(self, tag, attrs):
        if tag == "img":
            self.srcs.append(dict(attrs)["src"])


def embedded_images(html: str) -> list[str]:
    """The ``src`` of every ``<img>`` in ``html``, in document order."""
    parser = _Imgs()
    parser.feed(html)
    return parser.srcs


def untrained_model(feature_sets=("landsafe", "paper"), *, seed: int = 0) -> dict:
    """A valid model dict (the file's layout) of each feature set: untrained fuzzy and
    evidential engines, a Bayes engine per tier fitted on random features, no
    calibrators, operating points, learned fusion or ceiling."""
    import numpy as np
    from _engines_helpers import random_features, random_landsafe_features

    from landsafe.fusion import BayesEngine, EvidentialEngine, FuzzyEngine
    from landsafe.fusion.bayes import TieredBayes
    from landsafe.fusion.model import MODEL_SCHEMA, MODEL_VERSION

    rng = np.random.default_rng(seed)
    sets = {}
    for fs in feature_sets:
        make = random_landsafe_features if fs == "landsafe" else random_features
        fz = FuzzyEngine(feature_set=fs)
        ev = EvidentialEngine(fuzzy=fz)
        bayes = {t: BayesEngine(t, feature_set=fs).fit(make(rng, (400,), tier=t),
                                                         rng.random(400) < 0.5)
                 for t in (1, 2, 3)}
        sets[fs] = {"fuzzy": fz.to_dict(), "bayes": TieredBayes(bayes).to_dict(),
                    "evidential": {"form": ev.form, "score": ev.score,
                                   "reliability": ev.reliability, "use_certainty": True},
                    "weights": None, "learned": {}, "ceiling": None, "calibrators": {},
                    "operating_points": {}}
    return {"schema": MODEL_SCHEMA, "schema_version": MODEL_VERSION,
            "default_feature_set": feature_sets[0], "feature_sets": sets}

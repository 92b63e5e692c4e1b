"""Model JSON files of the engines: atomic writes, clear errors for missing or bad files."""

import json
import stat

import pytest

from landsafe.fusion import BayesEngine, FuzzyEngine, LearnedFusion, TieredBayes, load_bayes
from landsafe.terrain.config import ConfigError


def _learned(rng):
    s = {e: rng.random(200) for e in ("fuzzy", "bayes", "evidential")}
    return LearnedFusion().fit(s, (s["bayes"] > 0.5).astype(int))


@pytest.mark.parametrize("kind", ["fuzzy", "learned"])
def test_save_load_round_trip_is_atomic(kind, rng, tmp_path):
    obj = FuzzyEngine() if kind == "fuzzy" else _learned(rng)
    path = obj.save(tmp_path / "m.json")
    assert [p.name for p in tmp_path.iterdir()] == ["m.json"]  # no temp file left behind
    assert stat.S_IMODE(path.stat().st_mode) & 0o044  # ordinary permissions, not 0600
    again = type(obj).load(path)
    assert again.to_dict() == json.loads(path.read_text())


@pytest.mark.parametrize("load", [FuzzyEngine.load, LearnedFusion.load, BayesEngine.load,
                                  TieredBayes.load, load_bayes])
def test_missing_invalid_and_wrong_schema_files_raise_config_error(load, tmp_path):
    missing = tmp_path / "nope.json"
    with pytest.raises(ConfigError, match=r"nope\.json: no such file"):
        load(missing)
    junk = tmp_path / "junk.json"
    junk.write_text("{not json")
    with pytest.raises(ConfigError, match=r"junk\.json: not JSON"):
        load(junk)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"schema": "landsafe.something", "schema_version": 1}))
    with pytest.raises(ConfigError, match=r'other\.json: schema: "landsafe\.something": '
                                          r"expected 'landsafe\.fusion\."):
        load(other)
    listing = tmp_path / "list.json"
    listing.write_text("[1, 2]")
    with pytest.raises(ConfigError, match=r"list\.json: \(top level\): \[1, 2\]: expected a "
                                          "JSON object"):
        load(listing)


def test_wrong_version_names_the_file(rng, tmp_path):
    path = _learned(rng).save(tmp_path / "lf.json")
    data = json.loads(path.read_text())
    data["schema_version"] = 7
    path.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=r"lf\.json: schema_version: 7: expected 1"):
        LearnedFusion.load(path)

"""The schema of an evaluation's ``metrics.json``: a pydantic model, checked by ``report``.

``landsafe evaluate`` writes ``RESULTS/metrics.json``
(:mod:`landsafe.datasets.evaluation.evaluate`); ``landsafe report`` reads it.
:class:`MetricsFile` types what the report reads: ``engines`` a non-empty
mapping of known scores to tiers to metrics, every metric a finite number in
its range or ``null`` where it is undefined, the tables the report walks
objects of the right shape, ``warnings`` strings. Sections the report only
prints as key / value rows are JSON objects. Unknown top-level keys are refused.

Figures (``figures``: name -> path) are plain names in the results folder's
``figures/`` folder (no ``..``, no absolute path, a ``.png``), and from schema
version 3 on each has its SHA-256 in ``figure_sha256``, recorded when the
evaluation wrote it: ``report`` embeds a figure only when the file it reads,
not through a symbolic link, has that checksum. A version-2 file (no checksums)
still reads; its figures are not embedded.

The JSON Schema made from it ships as
``landsafe/datasets/schemas/metrics.schema.json`` (``python -m
landsafe.datasets.schema --write``). This module is on the dataset floor (not in
the experiment wing) so that the schema writer can reach it; it imports only
pydantic and the onboard chain's names.
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, model_validator

from landsafe.fusion._modelio import FieldProblem, describe, read_json_file
from landsafe.fusion.names import FEATURE_SETS, SCORES, SENSORS, TIER_KEYS
from landsafe.terrain.config import ConfigError

__all__ = ["FIGURE_PATTERN", "MAX_METRICS_BYTES", "METRICS_SCHEMA", "METRICS_VERSION",
           "MetricsFile", "metrics_json_schema", "read_metrics"]

METRICS_SCHEMA = "landsafe.metrics"
#: 3: ``figure_sha256`` (the checksum of every figure the evaluation wrote).
METRICS_VERSION = 3
#: A metrics file larger than this is refused before it is parsed.
MAX_METRICS_BYTES = 64 * 1024 * 1024
#: A figure path: ``figures/<plain name>.png`` inside the results folder.
FIGURE_PATTERN = r"^figures/[A-Za-z0-9_][A-Za-z0-9_.\-]{0,200}\.png$"

TierKey = Literal[TIER_KEYS]  # type: ignore[valid-type]
ScoreName = Literal[SCORES]  # type: ignore[valid-type]
FeatureSetName = Literal[tuple(FEATURE_SETS)]  # type: ignore[valid-type]
SensorName = Literal[SENSORS]  # type: ignore[valid-type]
LabelSet = Literal["pose", "terrain"]
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_]{1,64}$")]
Text = Annotated[str, Field(max_length=100_000)]
Share = Annotated[float, Field(ge=0.0, le=1.0)] | None
Number = float | None
Delta = Annotated[float, Field(ge=-1.0, le=1.0)] | None
Count = Annotated[int, Field(ge=0)] | None


class _Open(BaseModel):
    """Known keys typed (finite numbers or null); further keys allowed (JSON)."""

    model_config = ConfigDict(extra="allow", strict=True, allow_inf_nan=False)


class Calibrated(_Open):
    brier: Share = None
    ece: Share = None
    false_safe_rate: Share = None
    site_success: Share = None


class EngineTier(_Open):
    """Pooled cell metrics of one score in one tier (``aggregate``)."""

    roc_auc: Share = None
    average_precision: Share = None
    false_safe_rate: Share = None
    true_safe_rate: Share = None
    safe_area_at_99_recall: Share = None
    brier: Share = None
    ece: Share = None
    moderate_share: Share = None
    contrast: Share = None
    mean_score: Share = None
    site_success: Share = None
    site_success_random: Share = None
    n_cells: Count = None
    score_is_probability: bool | None = None
    calibrated: Calibrated | None = None
    undefined: dict[str, Text] = Field(default_factory=dict)


class OperatingPoint(_Open):
    threshold: Number = None
    source: Text | None = None
    false_safe_rate: Share = None
    safe_kept: Share = None


class Assessable(_Open):
    auc: Share = None
    coverage: Share = None
    operating_point: OperatingPoint | None = None


class Site(_Open):
    success: Share = None
    n_frames: Count = None


class Area(_Open):
    spearman_safe_fraction: Delta = None


class CauseAuc(_Open):
    auc: Share = None
    n_cells: Count = None


class AltitudeAuc(_Open):
    auc: Share = None


class HeadlineEntry(_Open):
    """One (feature set, label set, tier, score) of the headline table."""

    auc: Share = None
    auc_ci95: Annotated[list[Share], Field(min_length=2, max_length=2)] | None = None
    auc_pooled: Share = None
    at_or_below_chance: bool | None = None
    assessable: Assessable | None = None
    operating_point: OperatingPoint | None = None
    site: Site | None = None
    area: Area | None = None
    by_cause: dict[str, CauseAuc] = Field(default_factory=dict)
    by_altitude: dict[str, AltitudeAuc] = Field(default_factory=dict)
    n_frames: Count = None


class LabelBalance(_Open):
    binary: bool | None = None
    n_cells: Count = None
    unsafe_share: Share = None
    assessable_coverage: Share = None
    area_unsafe_threshold: Share = None
    unsafe_share_at: dict[str, Share] = Field(default_factory=dict)


class DatasetInfo(_Open):
    path: Text | None = None
    name: Text | None = None
    split: Text | None = None


class ModelInfo(_Open):
    path: Text | None = None
    provenance: dict[str, Any] = Field(default_factory=dict)


class FaultDelta(_Open):
    roc_auc: Delta = None
    average_precision: Delta = None
    false_safe_rate: Delta = None
    safe_area_at_99_recall: Delta = None
    brier: Delta = None
    site_success: Delta = None
    mean_score: Delta = None


class Fault(_Open):
    description: Text | None = None
    delta: dict[ScoreName, dict[TierKey, FaultDelta]] = Field(default_factory=dict)


class Agreement(_Open):
    n_agree: Count = None
    n_disagree: Count = None
    certainty_agree: Number = None
    certainty_disagree: Number = None
    spearman_conflict_certainty: Delta = None


class SensorFault(_Open):
    mean_score_shift: Delta = None
    m_theta_change: Delta = None
    frac_safe_to_unsafe: Share = None
    other_engines_score_shift: dict[str, Number] = Field(default_factory=dict)


class Claim(_Open):
    id: Text
    claim: Text
    verdict: Text
    evidence: Text


EngineTable = dict[ScoreName, dict[TierKey, EngineTier]]
def _figure_path(rel: str) -> str:
    if not re.match(FIGURE_PATTERN, rel):
        raise FieldProblem((), rel, "expected figures/<name>.png: a plain file name in the "
                                    "results folder's figures/ (no '..', no absolute path)")
    return rel


FigurePath = Annotated[str, AfterValidator(_figure_path),
                       Field(json_schema_extra={"pattern": FIGURE_PATTERN},
                             description="figures/<name>.png, relative to the results folder")]
Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$")]


class MetricsFile(BaseModel):
    """``RESULTS/metrics.json``."""

    model_config = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)

    schema_: Literal[METRICS_SCHEMA] = Field(alias="schema")  # type: ignore[valid-type]
    schema_version: Literal[2, 3]
    evaluation: dict[str, Any] = Field(default_factory=dict)
    headline: dict[FeatureSetName, dict[LabelSet, dict[TierKey, dict[ScoreName,
                                                                      HeadlineEntry]]]] = \
        Field(default_factory=dict)
    labels: dict[LabelSet, dict[TierKey, LabelBalance]] = Field(default_factory=dict)
    dataset: DatasetInfo | None = None
    model: ModelInfo | None = None
    engines: Annotated[EngineTable, Field(min_length=1, description="score -> tier -> metrics "
                                                                    "(the default feature set)")]
    engines_by_feature_set: dict[FeatureSetName, EngineTable] = Field(default_factory=dict)
    agreement: dict[TierKey, Agreement] = Field(default_factory=dict)
    timings: dict[Name, dict[str, Any]] = Field(default_factory=dict)
    faults: dict[Name, Fault] = Field(default_factory=dict)
    evidential_fault: dict[SensorName, dict[TierKey, SensorFault]] = Field(default_factory=dict)
    evidential_degraded: dict[SensorName, dict[TierKey, SensorFault]] = \
        Field(default_factory=dict)
    detectors: dict[str, Any] = Field(default_factory=dict)
    registration: dict[str, Any] = Field(default_factory=dict)
    figures: dict[Name, FigurePath] = Field(default_factory=dict)
    figure_captions: dict[Name, Text] = Field(default_factory=dict)
    figure_sha256: dict[Name, Sha256] = Field(
        default_factory=dict, description="SHA-256 of every figure as the evaluation wrote it")
    warnings: list[Text] = Field(default_factory=list)
    claims: list[Claim] = Field(default_factory=list)

    @model_validator(mode="after")
    def _figures(self):
        if self.schema_version >= 3:
            for name in self.figures:
                if name not in self.figure_sha256:
                    raise FieldProblem(("figure_sha256", name), "missing",
                                       "expected the SHA-256 the evaluation recorded for "
                                       "this figure")
        for name in self.figure_sha256:
            if name not in self.figures:
                raise FieldProblem(("figure_sha256", name), self.figure_sha256[name],
                                   "expected a checksum of a listed figure only")
        return self

    @classmethod
    def check(cls, data, *, source: str) -> MetricsFile:
        """``data`` validated; ConfigError ``source: key path: value: expected`` if not."""
        if isinstance(data, cls):
            return data
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            raise ConfigError(describe(exc, source)) from None


def read_metrics(path) -> tuple[dict, MetricsFile]:
    """The JSON object of a ``metrics.json`` and its validation, read at the boundary."""
    data = read_json_file(path, what="metrics", max_bytes=MAX_METRICS_BYTES)
    return data, MetricsFile.check(data, source=str(path))


def metrics_json_schema() -> dict:
    """The JSON Schema (draft 2020-12) of ``metrics.json`` (:class:`MetricsFile`)."""
    schema = MetricsFile.model_json_schema(by_alias=True)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": f"urn:landsafe:metrics:{METRICS_VERSION}", **schema}

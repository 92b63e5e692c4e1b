"""The dataset card's hazard table: shares of cells failing each cause per split and tier."""

from landsafe.datasets.card import render_card
from landsafe.datasets.recipe import load_recipe


def _line(split, terrain, tier, n, **shares):
    return {"split": split, "terrain": terrain, "tier": tier, "n_cells": n,
            "safe_fraction": 1.0 - max(shares.values(), default=0.0),
            **{f"{h}_fraction": v for h, v in shares.items()}}


def test_card_weights_shares_by_cells_counts_terrains_and_warns_on_absent_causes():
    lines = [
        _line("train", "t0000", 3, 100, slope=0.1, roughness=0.02, rock=0.0, crater=0.05),
        _line("train", "t0001", 3, 300, slope=0.0, roughness=0.0, rock=0.2, crater=0.01),
        _line("val", "t0002", 3, 100, slope=0.3, roughness=0.1, rock=0.0, crater=0.2),
    ]
    card = render_card(recipe=load_recipe("small"), lines=lines, planned=3)
    # slope 0.1 * 100 / 400 = 0.025 in one of two terrains; rock 0.2 * 300 / 400 = 0.15
    assert "| train | 3 | 400 | 0.825 | 0.025 (1/2) | 0.005 (1/2) | 0.150 (1/2) | 0.020 (2/2) |" \
        in card
    assert "| val | 3 | 100 | 0.700 | 0.300 (1/1) | 0.100 (1/1) | 0.000 (0/1) | 0.200 (1/1) |" \
        in card
    assert "**Warning: hazard causes absent.** No cell fails rock in val tier 3." in card
    assert "train tier 3" not in card.split("**Warning")[1]


def test_card_has_no_warning_when_every_cause_is_present():
    lines = [_line("train", "t0000", 2, 10, slope=0.1, roughness=0.1, rock=0.1, crater=0.1)]
    assert "Warning" not in render_card(recipe=load_recipe("small"), lines=lines, planned=1)

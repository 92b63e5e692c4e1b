"""A real ``torch.utils.data.DataLoader`` over a mixed-tier dataset (``make test-ml``).

torch is not in the default test environment (a CPU wheel is ~200 MB, the
default CUDA one ~5 GB): without it this module is skipped. ``make test-ml``
installs the ``[ml]`` extra and runs it.
"""

import numpy as np
import pytest
from _torch_view_helpers import SENSORS, build_mixed

import landsafe.datasets as lds


@pytest.fixture(scope="module")
def torch():
    # imported here, not at collection: the other tests check that reading never imports torch
    return pytest.importorskip("torch")


@pytest.fixture(scope="module")
def mixed(torch, tmp_path_factory):
    return build_mixed(tmp_path_factory.mktemp("ml") / "ds", terrains=2)  # 8 frames, tiers 1-3


def nan_to_zero(item):
    """A transform that must pickle into the workers: NaN -> 0 in the camera, with its mask."""
    out = dict(item)
    out["camera_mask"] = np.isfinite(item["camera"])
    out["camera"] = np.nan_to_num(item["camera"], nan=0.0)
    return out


def test_a_shuffled_batch_of_mixed_tiers_with_truth_collates(torch, mixed):
    from torch.utils.data import DataLoader

    torch_dtype = {np.dtype(np.float32): torch.float32, np.dtype(np.float64): torch.float64,
                   np.dtype(np.int32): torch.int32, np.dtype(np.int64): torch.int64,
                   np.dtype(bool): torch.bool}
    view = lds.open(mixed).torch_view(truth=True)
    assert len(view) == 8
    index = {view[i]["id"]: i for i in range(len(view))}
    loader = DataLoader(view, batch_size=4, num_workers=2, shuffle=True,
                        generator=torch.Generator().manual_seed(0))
    seen, tiers_in_a_batch = [], []
    for batch in loader:
        assert list(batch) == view.keys
        assert isinstance(batch["id"], list) and len(batch["id"]) == 4
        for k, (shape, dtype) in view.spec.items():
            t = batch[k]
            assert isinstance(t, torch.Tensor), k
            assert tuple(t.shape) == (4, *shape), k
            assert t.dtype == torch_dtype[np.dtype(dtype)], k
        tiers_in_a_batch.append(set(batch["tier"].tolist()))
        for row, sid in enumerate(batch["id"]):
            item = view[index[sid]]
            seen.append(sid)
            for k in view.spec:
                np.testing.assert_array_equal(batch[k][row].numpy(), np.asarray(item[k]),
                                              err_msg=f"{sid} {k}")
            for s in SENSORS:
                assert bool(batch[f"active_{s}"][row]) == (s in
                                                           view.dataset[index[sid]].meta["active"])
    assert sorted(seen) == sorted(index)
    assert any(len(t) > 1 for t in tiers_in_a_batch)  # tiers were mixed inside a batch
    assert set().union(*tiers_in_a_batch) == {1, 2, 3}


def test_selection_and_a_transform_run_in_the_workers(torch, mixed):
    from torch.utils.data import DataLoader

    view = lds.open(mixed).torch_view(sensors=("camera", "radar"), labels=("labels",),
                                      transform=nan_to_zero)
    batches = list(DataLoader(view, batch_size=4, num_workers=2))
    cam = torch.cat([b["camera"] for b in batches])
    mask = torch.cat([b["camera_mask"] for b in batches])
    tier = torch.cat([b["tier"] for b in batches])
    assert torch.isfinite(cam).all() and mask.dtype == torch.bool
    assert not mask[tier == 1].any() and mask[tier >= 2].any()
    assert (cam[~mask] == 0).all()
    assert not any(k.startswith(("lidar", "valid_lidar", "labels_terrain")) for k in batches[0])
    assert batches[0]["radar_waveform"].shape == (4, 5, 5, 48)

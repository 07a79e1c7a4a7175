"""Every depth model shipped in ``depth/pretrained/`` (issue 12): it loads by name from the
package with no other file, predicts a depth map with structure on a frame the test renders,
and scores a loose AbsRel bound on a small scene of its world generated here (scene seeds no
training split uses). The bound catches a broken, truncated or swapped file; the models' real
figures are in docs/models.md. With no model shipped there is nothing to collect."""

from __future__ import annotations

import numpy as np
import pytest

from depth.pretrained import known_models

SHIPPED = sorted(known_models())
#: Each world's test data, from the robot's camera rig the models are trained on
#: (scene seeds 7000-7002: no training split's).
WORLDS = {"street": "street_robot_data", "indoor": "indoor_robot_data"}
#: The world of each shipped model (its name, where that is a world).
MODEL_WORLDS = {"street_monodepth2": "street"}


def world_of(name: str) -> str:
    return MODEL_WORLDS.get(name, name)


def test_every_shipped_model_has_a_world_and_a_card():
    from pathlib import Path

    cards = (Path(__file__).resolve().parents[2] / "docs" / "models.md").read_text()
    for name in SHIPPED:
        assert world_of(name) in WORLDS, (
            f"shipped model {name!r} has no test world; add it to MODEL_WORLDS"
        )
        assert f"## `{name}`" in cards, f"docs/models.md has no card for {name!r}"


def test_shipped_models_fit_the_size_budget():
    """At most 25 MB a model and 60 MB in all (issue 12), as the files are, not as listed."""
    from depth.pretrained import models_folder

    folder = models_folder()
    sizes = {n: (folder / e["file"]).stat().st_size for n, e in known_models().items()}
    assert all(b <= 25e6 for b in sizes.values()), sizes
    assert sum(sizes.values()) <= 60e6, sizes


@pytest.mark.parametrize("name", SHIPPED)
def test_a_shipped_model_predicts_real_depth_on_its_world(name, request, one_torch_thread):
    from depth.estimator import DepthEstimator
    from depth.evaluation import evaluate, sim_samples
    from depth.protocols import get_protocol
    from depth.readers.sim import SimDataset

    est = DepthEstimator.from_pretrained(name)
    ds = SimDataset(request.getfixturevalue(WORLDS[world_of(name)]))
    s, i, side = ds.split("test")[0]
    depth = est.predict(ds.rgb(s, i, side))[0]
    assert np.isfinite(depth).all() and depth.min() > 0
    assert depth.std() / depth.mean() > 0.1, "a flat prediction: the model file is broken"

    protocol = get_protocol("sim", world_of(name))
    config = protocol.metric_config("MS" if est.scale == "metric" else "M")
    entries = ds.split("test")
    result = evaluate(
        sim_samples(ds, entries),
        lambda image: est.predict(image)[0],
        protocol,
        config,
        input_size=est.input_size,
        n_examples=0,
        total=len(entries),
        progress=False,
    )
    abs_rel = result.accumulator.summary()["metrics"]["abs_rel"]
    assert abs_rel < 0.3, f"{name}: AbsRel {abs_rel:.3f} on a fresh {name} scene"

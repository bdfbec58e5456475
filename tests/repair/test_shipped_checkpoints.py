"""Every checkpoint shipped in the package loads and still reaches its recorded check metrics."""

import pytest

from repair_jax.repair import inference

SHIPPED = inference.available_checkpoints()


@pytest.mark.skipif(not SHIPPED, reason="no checkpoints shipped yet")
@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_checkpoint_matches_its_recorded_metrics(name):
    repairer = inference.Repairer.from_pretrained(name)
    check = repairer.config["check"]
    measured = inference.check_metrics(repairer, check["label"])
    for key, value in check["metrics"].items():
        assert measured[key] == pytest.approx(value, rel=1e-3, abs=1e-5), key

"""Helpers shared by the estimator tests."""

from __future__ import annotations

from collections.abc import Callable

import pytest
import torch


def _randomize_batchnorm(model: torch.nn.Module, generator: torch.Generator) -> None:
    """BatchNorm statistics and affine parameters of a trained-looking model (a fresh one's are the identity)."""
    for mod in model.modules():
        if isinstance(mod, torch.nn.modules.batchnorm._BatchNorm):
            c = mod.num_features
            mod.running_mean.copy_(torch.rand(c, generator=generator) * 0.4 - 0.2)
            mod.running_var.copy_(torch.rand(c, generator=generator) * 1.5 + 0.5)
            mod.weight.data.copy_(torch.rand(c, generator=generator) + 0.5)
            mod.bias.data.copy_(torch.rand(c, generator=generator) * 0.2 - 0.1)


@pytest.fixture(scope="session")
def randomize_batchnorm() -> Callable[[torch.nn.Module, torch.Generator], None]:
    return _randomize_batchnorm


@pytest.fixture
def labelled_ingested(ingested, tmp_path) -> tuple[str, object]:
    """The session's ingested dataset labelled into ``tmp_path``: ``(repo_id, root)``."""
    from vibeact.clone.label import label_dataset
    from vibeact.data.dataset import open_dataset

    report = label_dataset(open_dataset(ingested.repo_id, ingested.root), tmp_path / "labelled", progress=False)
    return ingested.repo_id, report.root

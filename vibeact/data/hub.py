"""Pushing datasets to the Hugging Face Hub with LeRobot's tag conventions plus content-version tags.

One push is one commit of every file of the dataset (parquet, ``meta/``, ``audio/``) and a dataset card.
It then moves LeRobot's codebase tag (``v3.0``) to that commit, as ``LeRobotDataset.push_to_hub`` does,
so ``LeRobotDataset(repo_id)`` keeps resolving, and adds the immutable tag ``vibeact-<content version>``.
A named content version is loaded through LeRobot's ``revision``:
``open_dataset(repo_id, revision=content_tag("1.1"))``.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass
from pathlib import Path

from huggingface_hub import CommitOperationAdd, HfApi
from huggingface_hub.errors import RevisionNotFoundError

from vibeact import schema
from vibeact.data.lock import locks_output
from vibeact.data.meta import VibeactMeta
from vibeact.errors import VibeactDataError


def content_tag(version: str) -> str:
    """Hub tag of a content version: ``1.2`` → ``vibeact-1.2``."""
    return f"{schema.CONTENT_TAG_PREFIX}{version}"


@dataclass
class PushPlan:
    """What a push uploads and tags."""

    repo_id: str
    operations: list[CommitOperationAdd]
    tags: list[str]
    commit_message: str
    commit_oid: str | None = None


def _card(root: Path, repo_id: str, meta: VibeactMeta) -> bytes:
    from lerobot.datasets.dataset_metadata import LeRobotDatasetMetadata
    from lerobot.datasets.utils import create_lerobot_dataset_card

    from vibeact.data._lerobot import LeRobotDataset  # noqa: F401  (quiet LeRobot's import first)

    info = LeRobotDatasetMetadata(repo_id, root=root).info
    card = create_lerobot_dataset_card(tags=["vibeact", "audio", "tactile"], dataset_info=info,
                                       license="apache-2.0", repo_id=repo_id)
    return str(card).encode()


def plan_push(root: str | Path, repo_id: str) -> PushPlan:
    """The commit operations and tags a push of the dataset at ``root`` makes."""
    from vibeact.data._lerobot import CODEBASE_VERSION

    root = Path(root)
    meta = VibeactMeta.load(root)
    files = sorted(p for p in root.rglob("*") if p.is_file() and not p.name.startswith("."))
    missing = [ep.file for ep in meta.audio_episodes if not (root / ep.file).exists()]
    if missing:
        raise VibeactDataError("audio file missing", file=root / missing[0], field=schema.AUDIO_KEY)
    ops = [CommitOperationAdd(path_in_repo=p.relative_to(root).as_posix(), path_or_fileobj=str(p))
           for p in files if p.relative_to(root).parts[0] != "images" and p.name != "README.md"]
    ops.append(CommitOperationAdd(path_in_repo="README.md", path_or_fileobj=_card(root, repo_id, meta)))
    return PushPlan(
        repo_id=repo_id,
        operations=ops,
        tags=[CODEBASE_VERSION, content_tag(meta.content_version)],
        commit_message=f"vibeact dataset, content version {meta.content_version} "
                       f"(schema {meta.schema_version}, {meta.history[-1]['op'] if meta.history else 'new'})",
    )


@locks_output("push", lambda root, *args, **kwargs: root)
def push_dataset(
    root: str | Path,
    repo_id: str,
    *,
    api: HfApi | None = None,
    private: bool | None = None,
    branch: str | None = None,
) -> PushPlan:
    """Upload the dataset at ``root`` to ``repo_id`` and tag it (see the module docstring)."""
    api = api or HfApi()
    plan = plan_push(root, repo_id)
    tag = plan.tags[1]
    api.create_repo(repo_id, repo_type="dataset", private=private, exist_ok=True)
    refs = api.list_repo_refs(repo_id, repo_type="dataset")
    if any(t.name == tag for t in refs.tags):
        raise VibeactDataError(
            "content version already on the Hub", file=Path(root) / schema.VIBEACT_META_PATH,
            field="content_version", expected=f"a version not yet tagged in {repo_id}", found=tag,
        )
    if branch:
        api.create_branch(repo_id, branch=branch, repo_type="dataset", exist_ok=True)
    commit = api.create_commit(repo_id, operations=plan.operations, commit_message=plan.commit_message,
                               repo_type="dataset", revision=branch)
    plan.commit_oid = commit.oid
    codebase = plan.tags[0]
    with contextlib.suppress(RevisionNotFoundError):
        api.delete_tag(repo_id, tag=codebase, repo_type="dataset")
    for t in plan.tags:
        api.create_tag(repo_id, tag=t, revision=commit.oid, repo_type="dataset")
    return plan

"""Push through huggingface_hub's own API objects against an in-memory Hub (no network)."""

from __future__ import annotations

import hashlib

import httpx
import packaging.version
import pytest
from huggingface_hub import CommitInfo, GitRefInfo, GitRefs, HfApi
from huggingface_hub.errors import RevisionNotFoundError

from vibeact import schema
from vibeact.data.dataset import open_dataset
from vibeact.data.hub import content_tag, push_dataset
from vibeact.data.tools import delete_episodes
from vibeact.errors import VibeactDataError


class MemoryHub(HfApi):
    """The HfApi calls a push makes, answered from memory: commits hold file bytes, tags name commits."""

    def __init__(self):
        super().__init__(token=False)
        self.repos: set[str] = set()
        self.commits: dict[str, dict[str, bytes]] = {}
        self.tags: dict[str, str] = {}
        self.calls: list[str] = []

    def create_repo(self, repo_id, *, repo_type=None, private=None, exist_ok=False, **kw):
        self.calls.append("create_repo")
        self.repos.add(repo_id)

    def list_repo_refs(self, repo_id, *, repo_type=None, **kw):
        return GitRefs(branches=[], converts=[],
                       tags=[GitRefInfo(name=t, ref=f"refs/tags/{t}", target_commit=c) for t, c in self.tags.items()])

    def create_commit(self, repo_id, operations, *, commit_message, repo_type=None, revision=None, **kw):
        self.calls.append("create_commit")
        files = {}
        for op in operations:
            with op.as_file() as fh:
                files[op.path_in_repo] = fh.read()
        oid = hashlib.sha1(repr(sorted(files)).encode() + str(len(self.commits)).encode()).hexdigest()
        self.commits[oid] = files
        url = f"https://huggingface.co/datasets/{repo_id}/commit/{oid}"
        return CommitInfo(commit_url=url, commit_message=commit_message, commit_description="", oid=oid)

    def delete_tag(self, repo_id, *, tag, repo_type=None, **kw):
        self.calls.append(f"delete_tag {tag}")
        if tag not in self.tags:
            response = httpx.Response(404, request=httpx.Request("DELETE", "https://huggingface.co"))
            raise RevisionNotFoundError("no such tag", response=response)
        del self.tags[tag]

    def create_tag(self, repo_id, *, tag, revision=None, repo_type=None, **kw):
        self.calls.append(f"create_tag {tag}")
        assert tag not in self.tags
        self.tags[tag] = revision

    def checkout(self, tag, dest):
        for path, data in self.commits[self.tags[tag]].items():
            (dest / path).parent.mkdir(parents=True, exist_ok=True)
            (dest / path).write_bytes(data)
        return dest


def test_push_uploads_everything_and_tags(two_session_root, tmp_path):
    hub = MemoryHub()
    plan = push_dataset(two_session_root, "you/ds", api=hub)
    assert plan.tags == ["v3.0", content_tag("1.0")] == ["v3.0", "vibeact-1.0"]
    assert hub.tags == {"v3.0": plan.commit_oid, "vibeact-1.0": plan.commit_oid}
    files = hub.commits[plan.commit_oid]
    local = {p.relative_to(two_session_root).as_posix() for p in two_session_root.rglob("*") if p.is_file()}
    assert local <= set(files)
    assert schema.VIBEACT_META_PATH in files and any(f.startswith("audio/") and f.endswith(".flac") for f in files)
    assert b"LeRobot" in files["README.md"]
    # what was uploaded under the content tag is a whole dataset
    copy = open_dataset("you/ds", hub.checkout("vibeact-1.0", tmp_path / "snapshot"))
    original = open_dataset("you/ds", two_session_root)
    assert copy.num_frames == original.num_frames
    assert (copy.audio_window(1, 0.5)[0] == original.audio_window(1, 0.5)[0]).all()


def test_second_version_moves_codebase_tag_and_keeps_the_first(two_sessions, tmp_path):
    hub = MemoryHub()
    first = push_dataset(two_sessions.root, "you/ds", api=hub)
    with pytest.raises(VibeactDataError, match="vibeact-1.0"):
        push_dataset(two_sessions.root, "you/ds", api=hub)  # same content version again
    newer = delete_episodes(two_sessions, [0], tmp_path / "newer")
    second = push_dataset(newer, "you/ds", api=hub)
    assert hub.tags["vibeact-1.0"] == first.commit_oid
    assert hub.tags["vibeact-1.1"] == hub.tags["v3.0"] == second.commit_oid
    assert hub.calls.count("delete_tag v3.0") == 2


def test_content_tags_are_invisible_to_lerobot_version_resolution(two_session_root, monkeypatch):
    from lerobot.datasets import utils as lerobot_utils

    hub = MemoryHub()
    push_dataset(two_session_root, "you/ds", api=hub)
    monkeypatch.setattr(lerobot_utils, "HfApi", lambda *a, **k: hub)
    assert lerobot_utils.get_repo_versions("you/ds") == [packaging.version.parse("v3.0")]
    assert lerobot_utils.get_safe_version("you/ds", "v3.0") == "v3.0"

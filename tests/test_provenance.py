"""A figure's provenance names its commit: from the checkout, or, in a copy of the tree without git,
from DEXPOUR_COMMIT."""

from __future__ import annotations

from dexpour_ti import provenance


def test_commit_from_the_checkout_or_the_environment(tmp_path, monkeypatch):
    if (provenance.ROOT / ".git").exists():
        commit = provenance.git_commit()
        assert commit is not None and len(commit.split("+")[0]) == 40  # this checkout's HEAD
    monkeypatch.setattr(provenance, "ROOT", tmp_path)  # a copy of the tree: no .git
    monkeypatch.delenv("DEXPOUR_COMMIT", raising=False)
    assert provenance.git_commit() is None
    monkeypatch.setenv("DEXPOUR_COMMIT", "ecab54c")
    assert provenance.git_commit() == "ecab54c"

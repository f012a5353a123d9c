"""graspmatch.diskcache: entries keyed by input and code, rebuilt when corrupt, never required."""

from __future__ import annotations

import numpy as np
import pytest

from graspmatch import diskcache


@pytest.fixture
def root(tmp_path, monkeypatch):
    monkeypatch.setenv("GRASPMATCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def test_built_once_then_read(root):
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(5.0), "s": np.array(["x", "yz"])}

    a = diskcache.cached("k", "key1", build)
    b = diskcache.cached("k", "key1", build)
    assert len(calls) == 1
    np.testing.assert_array_equal(a["a"], b["a"])
    assert b["s"].tolist() == ["x", "yz"]
    assert (root / "k" / "key1.npz").is_file()
    assert not list((root / "k").glob(".tmp-*"))  # written atomically, nothing left behind


def test_corrupt_or_incomplete_entries_are_rebuilt(root):
    (root / "k").mkdir(parents=True)
    (root / "k" / "bad.npz").write_bytes(b"not a zip file")
    out = diskcache.cached("k", "bad", lambda: {"a": np.ones(2)})
    np.testing.assert_array_equal(out["a"], np.ones(2))
    # an entry without the arrays the caller needs counts as absent
    out = diskcache.cached("k", "bad", lambda: {"a": np.ones(2), "b": np.zeros(1)}, names=("a", "b"))
    assert "b" in out and "b" in diskcache.cached("k", "bad", lambda: {}, names=("a", "b"))


def test_an_unwritable_cache_only_costs_the_rebuild(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    monkeypatch.setenv("GRASPMATCH_CACHE", str(blocker))  # a file where the folder should be
    out = diskcache.cached("k", "key", lambda: {"a": np.arange(3)})
    np.testing.assert_array_equal(out["a"], np.arange(3))


def test_keys_follow_content_and_code():
    a = np.arange(6.0)
    assert diskcache.key_of(a, "x") == diskcache.key_of(a.copy(), "x")
    assert diskcache.key_of(a, "x") != diskcache.key_of(a + 1e-12, "x")
    assert diskcache.key_of(a, "x") != diskcache.key_of(a.astype(np.float32), "x")
    assert diskcache.source_key("graspmatch.objects") != diskcache.source_key("graspmatch.params")


def test_mesh_files_read_through_the_cache_give_the_same_object(root, tmp_path):
    import trimesh

    from graspmatch.objects import load_object

    p = tmp_path / "box.ply"
    trimesh.creation.box(extents=(0.05, 0.04, 0.03)).export(p)
    first = load_object(p, units="m")
    assert list((root / "mesh-read").glob("*.npz")) and list((root / "mesh-repair").glob("*.npz"))
    second = load_object(p, units="m")
    np.testing.assert_array_equal(first.mesh.vertices, second.mesh.vertices)
    np.testing.assert_array_equal(first.mesh.faces, second.mesh.faces)
    assert first.repairs == second.repairs and first.watertight == second.watertight
    # another file content is another entry
    trimesh.creation.box(extents=(0.06, 0.04, 0.03)).export(p)
    assert load_object(p, units="m").extents_m[0] == pytest.approx(0.06)

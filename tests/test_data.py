"""Dataset manifests, the cache location and hash-checked fetch (no network: file:// URLs)."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import pytest

from uvbrdf.cli.main import main
from uvbrdf.errors import UvbrdfError
from uvbrdf.library import data


# ---------------------------------------------------------------------------------------------
# manifests
# ---------------------------------------------------------------------------------------------
def test_every_manifest_satisfies_the_schema():
    names = data.list_manifests()
    assert {"merl-100", "merl-nbrdf"} <= set(names)
    for n in names:
        m = data.read_manifest(n)
        assert m["schema"] == data.MANIFEST_SCHEMA and m["name"] == n
        for k in ("title", "description", "homepage"):
            assert isinstance(m[k], str) and m[k]
        assert m["licence"]["spdx"] and m["citation"]["text"]
        assert m["homepage"].startswith("https://")
        for f in m["files"]:
            assert f["size"] is None or f["size"] > 0
            assert all(u.split(":")[0] in ("http", "https", "ftp", "file") for u in f["urls"])


def test_merl_nbrdf_manifest_facts(shared_dir):
    m = data.read_manifest("merl-nbrdf")
    (f,) = m["files"]
    assert f["name"] == "merl_nbrdf.zip" and f["size"] == 461136
    assert f["sha256"] == "d1678c0cc5059f315d3d3284f36f3082787474106d72e3cae41fbad76d8f271a"
    assert f["urls"] == ["https://github.com/asztr/Neural-BRDF/raw/"
                         "e229dda3308c78f05e57dbc9455326884f766301/data/merl_nbrdf.zip"]
    assert "MIT" in m["licence"]["spdx"] and "CC-BY-SA-4.0" in m["licence"]["spdx"]
    assert "Sztrajman" in m["citation"]["text"] and "2021" in m["citation"]["text"]
    zp = shared_dir / "merl_fits" / "merl_nbrdf.zip"
    assert zp.stat().st_size == f["size"] and data.sha256_file(zp) == f["sha256"]


def test_merl_100_manifest_facts(shared_dir):
    m = data.read_manifest("merl-100")
    names = (shared_dir / "merl_fits" / "materials.txt").read_text().split()
    assert [f["name"] for f in m["files"]] == [f"{n}.binary" for n in names]
    assert all(f["size"] == 34_992_012 and f["sha256"] is None for f in m["files"])
    assert m["licence"]["spdx"] == "CC-BY-SA-4.0"
    assert m["homepage"] == "https://www.merl.com/research/downloads/BRDF"
    assert "https://cdfg.csail.mit.edu/wojciech/brdfdatabase" in m["mirrors"]
    cit = m["citation"]["text"]
    for word in ("Matusik", "Pfister", "Brand", "McMillan", "A Data-Driven Reflectance Model",
                 "22(3)", "2003"):
        assert word in cit


@pytest.mark.parametrize("change, msg", [
    (lambda m: m.pop("licence"), "missing fields licence"),
    (lambda m: m.update(schema="other/9"), "schema"),
    (lambda m: m["files"][0].update(sha256="ABC"), "sha256"),
    (lambda m: m["files"][0].update(size=-3), "size"),
    (lambda m: m["files"][0].update(name="../x"), "plain file name"),
    (lambda m: m["files"].append(dict(m["files"][0])), "repeated"),
    (lambda m: m["files"][0].pop("urls"), "misses urls"),
    (lambda m: m.update(files=[]), "non-empty"),
])
def test_validate_manifest_rejects(change, msg):
    m = json.loads(json.dumps(data.read_manifest("merl-nbrdf")))
    data.validate_manifest(m)
    change(m)
    with pytest.raises(UvbrdfError, match=msg):
        data.validate_manifest(m)


def test_cache_and_data_dirs(monkeypatch, tmp_path):
    import pooch

    monkeypatch.setenv("UVBRDF_CACHE_DIR", str(tmp_path / "c"))
    assert data.cache_dir() == tmp_path / "c"
    assert data.dataset_cache_dir("x") == tmp_path / "c" / "data" / "x"
    monkeypatch.delenv("UVBRDF_CACHE_DIR")
    assert data.cache_dir() == Path(pooch.os_cache("uvbrdf"))
    monkeypatch.delenv("UVBRDF_DATA_DIR", raising=False)
    assert data.data_dir() is None
    monkeypatch.setenv("UVBRDF_DATA_DIR", str(tmp_path))
    assert data.data_dir() == tmp_path
    with pytest.raises(UvbrdfError, match="no manifest"):
        data.read_manifest("does-not-exist")


# ---------------------------------------------------------------------------------------------
# fetch, against toy manifests
# ---------------------------------------------------------------------------------------------
@pytest.fixture
def toy(tmp_path, monkeypatch, cache_dir):
    """A manifest folder with dataset 'toy' (one file with a sha256, one with size only)."""
    src = tmp_path / "server"
    src.mkdir()
    a = os.urandom(5000)
    b = b"size-only" * 100
    (src / "a.bin").write_bytes(a)
    (src / "b.bin").write_bytes(b)
    mdir = tmp_path / "manifests"
    mdir.mkdir()

    def write(files: list[dict]) -> None:
        m = {"schema": data.MANIFEST_SCHEMA, "name": "toy", "title": "t", "description": "d",
             "licence": {"spdx": "CC0-1.0"}, "citation": {"text": "nobody"},
             "homepage": "https://example.org", "files": files}
        (mdir / "toy.json").write_text(json.dumps(m))

    files = [
        {"name": "a.bin", "size": len(a), "sha256": hashlib.sha256(a).hexdigest(),
         "urls": [(src / "a.bin").as_uri()]},
        {"name": "b.bin", "size": len(b), "sha256": None, "urls": [(src / "b.bin").as_uri()]},
    ]
    write(files)
    monkeypatch.setenv("UVBRDF_MANIFEST_DIR", str(mdir))
    monkeypatch.delenv("UVBRDF_DATA_DIR", raising=False)
    return {"src": src, "a": a, "b": b, "files": files, "write": write}


def _leftovers(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir()) if d.is_dir() else []


def test_fetch_file_url_then_no_network(toy, cache_dir):
    paths = data.fetch("toy", progress=False)
    dest = cache_dir / "data" / "toy"
    assert paths == [dest / "a.bin", dest / "b.bin"]
    assert paths[0].read_bytes() == toy["a"] and paths[1].read_bytes() == toy["b"]
    assert _leftovers(dest) == ["a.bin", "b.bin"]          # no temporary files left
    # the source disappears: files present with the right hash are used without downloading
    for p in toy["src"].iterdir():
        p.unlink()
    assert data.fetch("toy", progress=False) == paths


def test_fetch_to_dest_and_from_data_dir(toy, tmp_path, monkeypatch):
    out = tmp_path / "out"
    paths = data.fetch("toy", dest=out, progress=False)
    assert [p.parent for p in paths] == [out, out]
    # a hand-fetched copy in $UVBRDF_DATA_DIR is found and copied, no download
    monkeypatch.setenv("UVBRDF_DATA_DIR", str(out))
    for p in toy["src"].iterdir():
        p.unlink()
    assert data.find_local_file("toy", "a.bin") == out / "a.bin"
    again = data.fetch("toy", dest=tmp_path / "copy", progress=False)
    assert again[0].read_bytes() == toy["a"]


def test_fetch_hash_mismatch_leaves_nothing(toy, cache_dir):
    files = toy["files"]
    files[0]["sha256"] = "0" * 64
    toy["write"](files)
    with pytest.raises(UvbrdfError, match="sha256 does not match") as e:
        data.fetch("toy", progress=False)
    assert "0" * 64 in str(e.value)
    assert "a.bin" not in _leftovers(cache_dir / "data" / "toy")
    assert not [n for n in _leftovers(cache_dir / "data" / "toy") if "part" in n]


def test_fetch_size_mismatch_without_hash(toy, cache_dir):
    files = toy["files"]
    files[1]["size"] = 12345
    toy["write"](files)
    with pytest.raises(UvbrdfError, match="expected 12345"):
        data.fetch("toy", progress=False)
    assert "b.bin" not in _leftovers(cache_dir / "data" / "toy")


def test_fetch_offline_message_says_where_to_put_the_file(toy, cache_dir):
    files = toy["files"]
    files[0]["urls"] = ["http://127.0.0.1:9/a.bin"]      # discard port: connection refused
    toy["write"](files)
    with pytest.raises(UvbrdfError) as e:
        data.fetch("toy", progress=False)
    msg = str(e.value)
    assert "could not download a.bin" in msg and "offline" in msg
    assert str(cache_dir / "data" / "toy" / "a.bin") in msg
    assert files[0]["sha256"] in msg and f"{files[0]['size']} bytes" in msg
    assert "UVBRDF_DATA_DIR" in msg
    assert not [n for n in _leftovers(cache_dir / "data" / "toy") if "part" in n]


def test_fetch_merl_nbrdf_uses_a_local_copy(shared_dir, tmp_path, monkeypatch, cache_dir):
    monkeypatch.setenv("UVBRDF_DATA_DIR", str(shared_dir))
    found = data.find_local_file("merl-nbrdf", "merl_nbrdf.zip")
    assert found == shared_dir / "merl_fits" / "merl_nbrdf.zip"
    (p,) = data.fetch("merl-nbrdf", dest=tmp_path / "d", progress=False)
    assert data.sha256_file(p) == data.read_manifest("merl-nbrdf")["files"][0]["sha256"]


def test_cli_fetch(toy, tmp_path, capsys):
    assert main(["fetch", "--list"]) == 0
    assert "toy" in capsys.readouterr().out
    assert main(["fetch", "toy", "--dest", str(tmp_path / "cli"), "--no-progress"]) == 0
    assert (tmp_path / "cli" / "a.bin").read_bytes() == toy["a"]
    assert main(["fetch", "unknown-set"]) == 2
    assert "no manifest" in capsys.readouterr().err

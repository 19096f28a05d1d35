"""The repository stands on its own: shipped sites by name, package data, site hashes, and
no path of the build machine in any shipped file (egomod.paths)."""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest

from egomod import paths
from egomod.errors import MapFormatError
from egomod.paths import (
    is_site_name,
    maps_dir,
    portable_path,
    resolve_site,
    shipped_sites,
    site_files,
    site_hash,
)

REPO = Path(__file__).resolve().parents[1]
MAPS = REPO / "maps"
OFFICE = MAPS / "office"
MACHINE_PATHS = ("/work/", "/home/", "/tmp/")


@pytest.fixture(autouse=True)
def _no_sites_override(monkeypatch):
    monkeypatch.delenv(paths.SITES_ENV, raising=False)
    monkeypatch.delenv(paths.LEGACY_SITES_ENV, raising=False)


@pytest.fixture
def junk_office(tmp_path, monkeypatch):
    """A working folder that holds a folder ``office`` which is not the shipped office."""
    (tmp_path / "office").mkdir()
    (tmp_path / "office" / "junk.txt").write_text("not a site\n")
    monkeypatch.chdir(tmp_path)
    return tmp_path / "office"


def copy_site(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("*.pt", "*.npz", "*.png"))
    return dst


# ---------------------------------------------------------------------- names and paths
@pytest.mark.parametrize("value, name", [
    ("office", True), ("hospital", True), ("my-site_2", True),
    ("./office", False), ("maps/office", False), ("/abs/office", False), ("office/", False),
    ("~/sites/office", False), ("~office", False), (".hidden", False), ("..", False),
    ("site.yaml", False), ("map.YML", False), ("", False), (Path("office"), False),
])
def test_what_counts_as_a_site_name(value, name):
    assert is_site_name(value) is name


def test_a_bare_name_is_the_shipped_site_even_beside_a_local_folder(junk_office):
    assert resolve_site("office") == maps_dir() / "office" == OFFICE
    assert resolve_site("./office").resolve() == junk_office
    assert resolve_site(Path("office")).resolve() == junk_office  # a Path is a path
    from egomod.maps import Site

    assert Site.load("office").directory == OFFICE


def test_flowplan_map_names_follow_the_same_rule(junk_office):
    from flowplan.costmap import resolve_map_path

    assert resolve_map_path("office") == (OFFICE / "map.yaml", OFFICE)
    with pytest.raises(MapFormatError, match="has no map.yaml"):
        resolve_map_path("./office")  # the local junk folder, taken as the path it is
    with pytest.raises(MapFormatError, match=r"map file 'nope\.yaml' does not exist"):
        resolve_map_path("nope.yaml")


def test_flowplan_places_by_name_from_a_folder_with_a_local_office(junk_office, capsys):
    from flowplan.cli import main

    (junk_office / "places.yaml").write_text("only_here: {x: 1.0, y: 1.0}\n")
    assert main(["places", "--map", "office"]) == 0
    out = capsys.readouterr().out
    assert "door_west" in out and "only_here" not in out


def test_an_unknown_name_is_one_line_listing_the_shipped_sites():
    with pytest.raises(MapFormatError) as e:
        resolve_site("offfice")
    msg = str(e.value)
    assert "\n" not in msg and "'offfice'" in msg and "hospital, office" in msg
    assert "./offfice" in msg  # says how to give a local folder


def test_an_unknown_name_on_the_command_line(capsys):
    from flowplan.cli import main

    assert main(["places", "--map", "offfice"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flowplan: error: no shipped site 'offfice'")
    assert "hospital, office" in err[0]


def test_a_missing_path_is_named():
    with pytest.raises(MapFormatError, match=r"site folder './nowhere' does not exist"):
        resolve_site("./nowhere")


# ---------------------------------------------------------------------- where the sites live
def test_sites_folder_order(tmp_path, monkeypatch):
    assert maps_dir() == MAPS  # in this checkout
    own = tmp_path / "sites"
    copy_site(OFFICE, own / "mine")
    monkeypatch.setenv(paths.LEGACY_SITES_ENV, str(tmp_path / "legacy"))
    assert maps_dir() == tmp_path / "legacy"  # the old name still works
    monkeypatch.setenv(paths.SITES_ENV, str(own))
    assert maps_dir() == own and shipped_sites() == ["mine"]  # the new name wins
    assert resolve_site("mine") == own / "mine"
    with pytest.raises(MapFormatError, match=r"\$EGOMOD_SITES\) are mine"):
        resolve_site("office")
    monkeypatch.setenv(paths.SITES_ENV, str(tmp_path / "absent"))
    with pytest.raises(MapFormatError, match="does not exist"):
        resolve_site("office")


def test_outside_a_checkout_the_sites_are_the_package_data(tmp_path, monkeypatch):
    monkeypatch.setattr(paths, "REPO_ROOT", tmp_path)  # as in site-packages: no pyproject.toml
    assert maps_dir() == paths.PACKAGE_SITES == REPO / "egomod" / "sites"


def test_pyproject_ships_every_package_and_every_site_file():
    tomllib = pytest.importorskip("tomllib")
    cfg = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    on_disk = {str(p.parent.relative_to(REPO)).replace(os.sep, ".")
               for top in ("egomod", "flowplan") for p in (REPO / top).rglob("__init__.py")}
    assert set(cfg["packages"]) == on_disk | {"egomod.sites"}
    assert cfg["package-dir"] == {"egomod.sites": "maps"}
    globs = cfg["package-data"]["egomod.sites"]
    site_data = [p.relative_to(MAPS).as_posix() for p in MAPS.rglob("*")
                 if p.is_file() and "__pycache__" not in p.parts]
    missing = [f for f in site_data if not any(fnmatch.fnmatch(f, g) and f.count("/")
                                               == g.count("/") for g in globs)]
    assert not missing, f"maps/ files a wheel would lack: {missing}"


# ---------------------------------------------------------------------- content hash
def test_site_hash_covers_geometry_and_behaviour_only(tmp_path):
    site = copy_site(OFFICE, tmp_path / "office_copy")
    h = site_hash(site)
    assert len(h) == 64 and int(h, 16) >= 0
    assert h == site_hash(site) == site_hash("office") == site_hash(OFFICE)  # path-free
    assert h != site_hash("hospital")
    rel = [p.relative_to(site).as_posix() for p in site_files(site)]
    assert rel[:1] == ["camera.yaml"] and "scenes/office_base.yaml" in rel
    assert rel == sorted(rel) and not any(r.endswith((".pt", ".npz", ".png")) for r in rel)

    (site / "egomod_world_10s.pt").write_bytes(b"retrained")  # a trained artefact: no change
    (site / "notes.txt").write_text("whatever\n")
    assert site_hash(site) == h

    y = site / "site.yaml"
    original = y.read_bytes()
    y.write_bytes(original.replace(b"14", b"15", 1))  # one byte
    assert site_hash(site) != h
    y.write_bytes(original)
    assert site_hash(site) == h
    (site / "scenes" / "extra.yaml").write_text("{}\n")
    assert site_hash(site) != h


def test_site_hash_separates_names_from_contents(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    (a / "site.yaml").write_text("x")
    (a / "places.yaml").write_text("")
    (b / "site.yaml").write_text("")
    (b / "places.yaml").write_text("x")  # same bytes in all, moved from file to file
    assert site_hash(a) != site_hash(b)


def test_site_hash_covers_the_raster_map_yaml_names(tmp_path):
    d = tmp_path / "lab"
    d.mkdir()
    (d / "map.yaml").write_text("image: floor.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    (d / "floor.pgm").write_bytes(b"P5 1 1 255 \x00")
    h = site_hash(d)
    (d / "floor.pgm").write_bytes(b"P5 1 1 255 \xfe")
    assert site_hash(d) != h
    assert [p.name for p in site_files(d)] == ["floor.pgm", "map.yaml"]


def test_site_hash_of_a_folder_without_site_files(tmp_path):
    with pytest.raises(MapFormatError, match="holds none of site.yaml"):
        site_hash(tmp_path)


# ---------------------------------------------------------------------- no machine paths
def test_portable_path_never_records_the_install_folder(tmp_path):
    assert portable_path(OFFICE / "egomod_world_10s.pt") == "maps/office/egomod_world_10s.pt"
    assert portable_path(paths.PACKAGE_SITES / "office" / "x.npz") == "maps/office/x.npz"
    assert portable_path("clips/c.npz") == "clips/c.npz"  # as given, not resolved
    assert portable_path(tmp_path / "c.npz") == str(tmp_path / "c.npz")


def test_a_prediction_records_the_shipped_checkpoint_without_the_machine_path():
    from egomod.predict import Predictor

    assert (Predictor.from_checkpoint(OFFICE / "egomod_world_10s.pt").source
            == "maps/office/egomod_world_10s.pt")


def _strings_of(path: Path) -> list[str]:
    """The text a shipped file carries: npz string arrays (headers, metadata), the pickled
    part of a torch checkpoint, or the file itself."""
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            return [str(z[k]) for k in z.files if z[k].dtype.kind in "US"]
    if path.suffix == ".pt":
        with zipfile.ZipFile(path) as z:
            return [z.read(n).decode("latin-1") for n in z.namelist() if n.endswith(".pkl")]
    return [path.read_bytes().decode("latin-1")]  # yaml, pgm, png, md: the raw bytes


SHIPPED = sorted(p for p in MAPS.rglob("*") if p.is_file() and "__pycache__" not in p.parts)


@pytest.mark.parametrize("path", SHIPPED, ids=[p.relative_to(MAPS).as_posix() for p in SHIPPED])
def test_no_shipped_file_carries_a_path_of_the_build_machine(path):
    for text in _strings_of(path):
        for bad in MACHINE_PATHS:
            assert bad not in text, f"{path.relative_to(REPO)} carries {bad!r}"


def test_the_shipped_prediction_names_its_checkpoint_and_clip_portably():
    with np.load(OFFICE / "mod.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["header"]))["metadata"]
    assert meta["checkpoint"] == "maps/office/egomod_world_10s.pt"
    assert meta["input"] == "maps/office/clip_loop_forward.npz"

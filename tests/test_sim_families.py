"""Scene families drawn from flow templates (egomod.sim.families, `egomod scenes generate`)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml

from egomod.cli import main
from egomod.errors import ConfigError
from egomod.maps import Site
from egomod.sim.families import (
    FAMILY_FILE,
    family_balance,
    generate_family,
    load_flow_template,
    parse_flow_template,
    reverse_scene,
    write_family,
)
from egomod.sim.scene import load_scene


@pytest.fixture(scope="module")
def office():
    return load_flow_template("office")


@pytest.fixture(scope="module")
def office_raw():
    site = Site.load("office")
    return site, yaml.safe_load((site.directory / "flows.yaml").read_text())


def test_same_seed_gives_identical_files_and_another_seed_differs(office):
    a = generate_family(office, count=6, seed=1)
    b = generate_family(office, count=6, seed=1)
    c = generate_family(office, count=6, seed=2)
    assert [s.text for s in a] == [s.text for s in b]
    assert [s.name for s in a] == [f"office_s1_{k:04d}" for k in range(6)]
    assert all(x.text != y.text for x, y in zip(a, c, strict=True))


@pytest.mark.parametrize("site", ["office", "hospital"])
def test_every_loop_and_path_occurs_in_both_senses_balanced(site):
    template = load_flow_template(site)
    scenes = generate_family(template, count=12, seed=0)
    balance = family_balance(scenes)
    directed = {e.name for e in template.elements if e.kind in ("loop", "path")}
    assert set(balance) == directed  # each occurs at least twice ...
    for name, b in balance.items():
        assert b["forward"] >= 1 and b["reverse"] >= 1, name  # ... in both senses ...
        assert abs(b["forward"] - b["reverse"]) <= 1, name  # ... as often as each other


@pytest.mark.parametrize("site", ["office", "hospital"])
def test_scenes_are_distinct_valid_and_within_the_template(site, tmp_path):
    template = load_flow_template(site)
    n = 20 if site == "hospital" else 10  # big enough for each of its 11 loops and paths
    scenes = generate_family(template, count=n, seed=3)  # to occur twice within the limit
    assert len({s.sha256 for s in scenes}) == len({s.text for s in scenes}) == n
    write_family(scenes, tmp_path, template=template, count=n, seed=3)
    s_site = Site.load(site)
    lo, hi = template.elements_per_scene
    two_way = []
    for s in scenes:
        scene = load_scene(tmp_path / f"{s.name}.yaml", places=s_site.places,
                           geometry=s_site.geometry)  # a valid scene file on its own
        assert scene.sha256 == s.sha256
        assert template.people[0] <= s.summary["people"] <= template.people[1] + 2
        assert scene.n_agents == s.summary["people"]
        kinds = [e["kind"] for e in s.summary["elements"]]
        assert lo <= len(kinds) <= hi and "loop" in kinds
        two_way.append("corridor" in kinds or len(kinds) < 2)
    # two-way traffic where a scene holds two elements or more (the top-up that gives every
    # loop and path two scenes may, rarely, add an element to a scene without it)
    assert np.mean(two_way) >= 0.8
    meta = json.loads((tmp_path / FAMILY_FILE).read_text())
    assert meta["count"] == n and meta["seed"] == 3 and meta["site"] == site
    assert [m["sha256"] for m in meta["scenes"]] == [s.sha256 for s in scenes]
    assert meta["template_sha256"] == template.sha256


def test_a_reverse_loop_walks_the_template_backwards(office):
    scenes = generate_family(office, count=8, seed=0)
    loop = office.element("door_loop")
    seen = set()
    for s in scenes:
        data = yaml.safe_load(s.text)
        for e in s.summary["elements"]:
            if e["name"] != "door_loop":
                continue
            main_group = next(g for g in data["groups"] if g["name"] == "door_loop")
            steps = main_group["journey"]["steps"]
            expect = list(loop.via) if e["sense"] == "forward" else list(reversed(loop.via))
            assert steps == expect
            counter = [g for g in data["groups"] if g["name"] == "door_loop_counter"]
            if counter:  # the minority walks the other way
                assert counter[0]["journey"]["steps"] == list(reversed(expect))
                assert counter[0]["count"] < main_group["count"] + 1
            seen.add(e["sense"])
    assert seen == {"forward", "reverse"}


def test_write_family_refuses_another_family_but_rewrites_the_same(office, tmp_path):
    scenes = generate_family(office, count=3, seed=0)
    write_family(scenes, tmp_path, template=office, count=3, seed=0)
    write_family(scenes, tmp_path, template=office, count=3, seed=0)  # same: fine
    with pytest.raises(ConfigError, match="not empty and not this family"):
        write_family(generate_family(office, count=3, seed=1), tmp_path, template=office,
                     count=3, seed=1)


# ---------------------------------------------------------------------- bad templates
def bad(raw, path: str, value):
    """``raw`` with the value at the dotted ``path`` replaced."""
    out = copy.deepcopy(raw)
    keys = path.split(".")
    d = out
    for k in keys[:-1]:
        d = d[int(k)] if isinstance(d, list) else d[k]
    d[keys[-1]] = value
    return out


@pytest.mark.parametrize(("path", "value", "message"), [
    ("elements.door_loop.via", ["door_w", "nowhere"],
     r"elements\.door_loop\.via\[1\]: unknown passage or place 'nowhere'"),
    ("elements.room_loop.via", ["room_sw", [7.0, 1.35]],
     r"elements\.room_loop\.via\[0\] -> via\[1\]: the straight leg .* crosses a wall"),
    ("elements.corridor_two_way.people", [2, 60],
     r"elements\.corridor_two_way\.people: up to 60 people do not fit this corridor"),
    ("people", [3, 500], r"people: up to 500 people do not fit the site"),
    ("passages.door_w", [[1.2, 2.85], [1.3, 2.85]], r"via\[.*\]: passage 'door_w' is 0.10 m"),
    ("passages.corridor_w", [[3.0, -1.0], [3.0, 2.7]], r"passage 'corridor_w' .* crosses a wall"),
    ("elements.door_loop.kind", "circle", r"elements\.door_loop\.kind: unknown element kind"),
    ("elements.door_loop.colour", "red", r"elements\.door_loop\.colour: unknown key"),
    ("elements.l_path.counter_share", [0.2, 0.6], r"counter_share: must stay below 0.5"),
    ("elements.corridor_two_way.counter_share", [0.1, 0.2], r"only loops and paths"),
    ("elements.desk_visit_east.via", [[13.4, 1.35], {"wait": "sofa"}, [13.4, 1.35]],
     r"no waiting set 'sofa'"),
    ("passages.A", [[1.0, 1.0], [2.0, 1.0]], r"passages\.A: 'A' is also a place name"),
    ("elements_per_scene", [1, 40], r"elements_per_scene: up to 40 elements"),
    ("model", {"kind": "social_force", "range_neighbor_repulsion": 1.0},
     r"model\.range_neighbor_repulsion: unknown key"),
])
def test_a_bad_template_is_one_config_error_naming_the_field(office_raw, path, value, message):
    site, raw = office_raw
    with pytest.raises(ConfigError, match=message):
        parse_flow_template(bad(raw, path, value), site=site, source="flows.yaml")


def test_the_cli_generates_and_refuses_a_bad_template_in_one_line(tmp_path, capsys):
    assert main(["scenes", "generate", "--site", "office", "--count", "4", "--seed", "0",
                 "--out", str(tmp_path / "fam")]) == 0
    out = capsys.readouterr().out
    assert "wrote 4 scenes" in out and "door_loop" in out
    assert len(list((tmp_path / "fam").glob("*.yaml"))) == 4
    site = Site.load("office")
    raw = yaml.safe_load((site.directory / "flows.yaml").read_text())
    broken = tmp_path / "flows.yaml"
    broken.write_text(yaml.safe_dump(bad(raw, "elements.door_loop.via", ["door_w", "x"])))
    assert main(["scenes", "generate", "--site", "office", "--count", "2", "--out",
                 str(tmp_path / "other"), "--template", str(broken)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown passage or place 'x'" in err[0]
    assert "Traceback" not in err[0]
    assert main(["scenes", "generate", "--site", "office", "--count", "0", "--out",
                 str(tmp_path / "none")]) == 2
    assert "count must be an integer >= 1" in capsys.readouterr().err


def test_people_are_split_by_weight_within_each_elements_bounds():
    from egomod.sim.families import _fit_shares

    assert _fit_shares(10, np.array([1.0, 1.0]), [(1, 9), (1, 9)]) == [5, 5]
    # 20 people, the first element holds at most 6: the other takes the rest
    assert _fit_shares(20, np.array([1.0, 1.0]), [(2, 6), (2, 40)]) == [6, 14]
    # 10 people, both full at 6 + 4: the bounds win
    assert _fit_shares(12, np.array([1.0, 3.0]), [(2, 6), (2, 4)]) == [6, 4]
    # minimums above the total: the minimums win
    assert _fit_shares(3, np.array([1.0, 1.0, 1.0]), [(2, 5)] * 3) == [2, 2, 2]
    assert _fit_shares(7, np.array([1.0, 1.0, 1.0]), [(1, 9)] * 3) == [3, 2, 2]


def test_a_family_uses_the_people_it_draws(office):
    scenes = generate_family(office, count=30, seed=5)
    people = sorted(s.summary["people"] for s in scenes)
    lo, hi = office.people
    assert lo <= people[0] and people[-1] <= hi + 2
    assert people[len(people) // 2] >= (lo + hi) / 2 - 2  # not squeezed by element bounds


def test_the_reversed_twin_walks_every_loop_the_other_way_and_loads(office, tmp_path):
    for s in generate_family(office, count=6, seed=3):
        data = yaml.safe_load(s.text)
        twin = reverse_scene(data)
        for g, t in zip(data["groups"], twin["groups"], strict=True):
            kind = g.get("journey", {}).get("kind")
            if kind in ("loop", "path"):
                assert t["journey"]["steps"] == list(reversed(g["journey"]["steps"]))
            else:  # waits, back-and-forth, standing people stay as they are
                assert t == g
        # twice reversed is the scene itself (up to the description), and the input is intact
        back = reverse_scene(twin)
        assert [g["journey"] for g in back["groups"] if "journey" in g] == [
            g["journey"] for g in data["groups"] if "journey" in g]
        assert yaml.safe_load(s.text) == data
        path = tmp_path / f"{s.name}_reversed.yaml"
        path.write_text(yaml.safe_dump(twin, sort_keys=False))
        site = Site.load("office")
        load_scene(path, places=site.places, geometry=site.geometry)  # a valid office scene

"""Every view of the default blueprints shows logged entities, resolved the way rerun resolves view contents.

The resolver below is written from rerun's documented entity-query semantics
(https://rerun.io/docs/reference/entity-queries), not from vibeact's code: each expression is an inclusion
(``+`` or no prefix) or an exclusion (``-``); an optional ``/**`` suffix matches the path itself and its whole
subtree; other uses of ``*`` are not supported (they match only an entity literally named so); ``$origin``
stands for the view's origin; among the rules matching a path the most specific wins, the last of equally
specific ones; a path no rule matches is excluded.
"""

from __future__ import annotations

import pytest

from vibeact import schema
from vibeact.viz import episode as ev
from vibeact.viz.layout import Camera, blueprint, label_view_contents
from vibeact.viz.live import LiveLogger
from vibeact.viz.rrd import read_rrd

REPO = "vibeact-tests/viz"  # the dataset of conftest.py's fixtures

#: the components a view kind draws (one of them must be on a matched entity)
DRAWS = {"TimeSeries": ("Scalars:scalars",), "2D": ("DepthImage:buffer",),
         "TextDocument": ("TextDocument:text",),
         "3D": ("Boxes3D:half_sizes", "Capsules3D:lengths", "Mesh3D:vertex_positions", "Points3D:positions",
                       "Arrows3D:vectors", "Ellipsoids3D:half_sizes", "Cylinders3D:lengths")}


def _norm(path: str) -> str:
    path = "/" + path.strip("/")
    return path if path != "/" else "/"


def _parse(expression: str, origin: str) -> tuple[bool, str, bool]:
    """``(include, path, subtree)`` of one query expression."""
    e = expression.strip()
    include = not e.startswith("-")
    e = e.lstrip("+-").strip().replace("$origin", origin)
    subtree = e.endswith("/**") or e == "**"
    base = e[:-3] if e.endswith("/**") else ("" if e == "**" else e)
    return include, _norm(base), subtree


def _matches(rule_path: str, subtree: bool, path: str) -> bool:
    if path == rule_path:
        return True
    return subtree and (rule_path == "/" or path.startswith(rule_path + "/"))


def resolve(expressions, origin: str, entities) -> set[str]:
    """The entities of ``entities`` that a view with these contents and origin shows."""
    if isinstance(expressions, str):
        expressions = [line for line in expressions.splitlines() if line.strip()]
    origin = _norm(origin)
    rules = [_parse(e, origin) for e in expressions]
    shown = set()
    for entity in entities:
        best = None  # (specificity, index, include)
        for i, (include, rule_path, subtree) in enumerate(rules):
            if not _matches(rule_path, subtree, entity):
                continue
            depth = 0 if rule_path == "/" else rule_path.count("/")
            key = (depth, 0 if subtree else 1, i)  # deeper, then exact over subtree, then later
            if best is None or key > best[0]:
                best = (key, include)
        if best is not None and best[1]:
            shown.add(entity)
    return shown


def views_of(bp):
    """Every view of a blueprint, tab pages included."""
    stack = [bp.root_container]
    while stack:
        node = stack.pop()
        if getattr(node, "kind", None) is None:
            yield node
        else:
            stack.extend(node.contents)


def check_views(bp, contents) -> list[str]:
    """Each view resolved against an ``.rrd``'s entities: problems (a view that shows nothing drawable, an
    explicit path that names no logged entity)."""
    entities = set(contents.entity_paths)
    problems, names = [], []
    for view in views_of(bp):
        names.append(view.name)
        exprs = view.contents if isinstance(view.contents, list | tuple) else [view.contents]
        shown = resolve(exprs, str(view.origin), entities)
        drawable = {e for e in shown if any(c in contents.components.get(e, ()) for c in DRAWS[view.class_identifier])}
        if not drawable:
            problems.append(f"{view.name!r} ({view.class_identifier}, {exprs}) shows no logged entity")
        for e in exprs:
            include, path, subtree = _parse(e, _norm(str(view.origin)))
            if include and not subtree and path not in entities:
                problems.append(f"{view.name!r}: {path} is not logged")
    assert len(names) == len(set(names)), "view names repeat"
    return problems


def test_resolver_follows_the_documented_examples():
    entities = {"/world", "/world/car/driver", "/world/car/hood", "/world/house", "/audio/index-1"}
    # the documentation's example
    assert resolve(["+ /world/**", "- /world", "- /world/car/**", "+ /world/car/driver"], "/", entities) == {
        "/world/car/driver", "/world/house"}
    assert resolve(["$origin/**"], "/world/car", entities) == {"/world/car/driver", "/world/car/hood"}
    assert resolve(["audio/index-*"], "/", entities) == set()  # the old blueprint's audio filter
    assert resolve(["audio/index-1"], "/", entities) == {"/audio/index-1"}


def test_episode_blueprint_views_all_show_logged_entities(labelled, checkpoint, tmp_path):
    out = tmp_path / "episode.rrd"
    ev.visualize_episode(REPO, labelled, 0, checkpoint=checkpoint, save=out, prediction_stride=40)
    contents = read_rrd(out)
    assert contents.blueprints == 1
    bp = ev.episode_blueprint(True, True, True, Camera((1.0, 0.0, 1.0), (0.0, 0.0, 0.5)), {"slip_magnitude": 0.01})
    assert check_views(bp, contents) == []
    # the views a person reads: 8 spectrograms, 4 audio plots, 5 tactile tabs x 4 fingers, 6 joint plots
    kinds = [v.class_identifier for v in views_of(bp)]
    assert kinds.count("2D") == 8 and kinds.count("3D") == 1 and kinds.count("TextDocument") == 1
    assert kinds.count("TimeSeries") == 4 + 5 * 4 + 6
    # a view that matches nothing is caught: a blueprint built for predictions the .rrd does not hold
    without = tmp_path / "no_predictions.rrd"
    ev.visualize_episode(REPO, labelled, 0, save=without)
    problems = check_views(bp, read_rrd(without))
    assert problems and all("predictions/" in p for p in problems)
    assert check_views(ev.episode_blueprint(True, False, True, None, {}), read_rrd(without)) == []


def test_live_blueprint_views_all_show_logged_entities(live_run, tmp_path):
    for root in (ev.PREDICTIONS, ev.LABELS):
        out = tmp_path / f"live_{root}.rrd"
        scene = live_run(out, 4, tactile_root=root, spectrogram_every=2)
        bp = LiveLogger.live_blueprint(root, scene, 1.0)
        assert check_views(bp, read_rrd(out)) == [], root


@pytest.mark.parametrize("quantity", ev.LABEL_QUANTITIES)
def test_label_plots_hold_label_estimate_and_probability_of_one_finger(quantity):
    for f in schema.FINGERS:
        c = label_view_contents(quantity, f, labels=True, predictions=True)
        assert c[0] == f"labels/{quantity}/{f}"
        expected = 1 + (quantity in ev.PREDICTION_QUANTITIES) + (f"{quantity}_prob" in ev.PROBABILITY_QUANTITIES)
        assert len(c) == expected and all(p.endswith(f"/{f}") for p in c)
    assert blueprint(predictions=False) is not None

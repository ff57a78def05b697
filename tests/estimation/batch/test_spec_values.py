"""Every value of a sweep spec is checked before any task runs (issue 16.4), and tasks write no files.

A bad value anywhere in an axis (not only its first), a parameter of the wrong type, or an output
option (``write``, ``save_range``, ...) is exit 2 naming the spec and the field, and the results file
is never created.
"""

from __future__ import annotations

import pytest

from calgraph.estimation.batch.spec import parse_spec
from calgraph.estimation.errors import InputError

CASES = [
    ("job: posegraph\naxes:\n  optimizer: [lm, gn, bogus]\n", "axes.optimizer[2]", "invalid choice 'bogus'"),
    ("job: posegraph\naxes:\n  max_iterations: [10, ten]\n", "axes.max_iterations[1]", "expects an integer"),
    ("job: posegraph\nparams: {cross_check: 'yes'}\n", "params.cross_check", "is a switch"),
    ("job: cluster\naxes:\n  method: [mountain, kmeans]\n", "axes.method[1]", "invalid choice 'kmeans'"),
    ("job: handeye\naxes:\n  robust_k: [1.0, wide]\n", "axes.robust_k[1]", "expects a number"),
    ("job: posegraph\nparams: {write: out.g2o}\n", "params.write", "do not write files of their own"),
    ("job: range\naxes:\n  save_range: [a.npy, b.npy]\n", "axes.save_range", "do not write files of their own"),
    ("job: posegraph\nparams: {args: ['--write', out.g2o]}\n", "params.args", "has no parameter 'args'"),
]


@pytest.mark.parametrize(("spec", "field", "says"), CASES, ids=[c[1] for c in CASES])
def test_every_spec_value_is_checked_before_anything_runs(cli, tmp_path, spec, field, says):
    (tmp_path / "s.yaml").write_text(spec + "seeds: [0]\n")
    r = cli("batch", "s.yaml", "--results", "r.jsonl", "--json")
    assert r.code == 2, r.stderr
    assert r.json["error"].startswith(f"s.yaml [{field}]: ") and says in r.json["error"], r.json
    assert not (tmp_path / "r.jsonl").exists()
    assert "Traceback" not in r.stderr


def test_good_values_of_every_type_pass(cli, tmp_path):
    spec = "job: cluster\nparams: {dataset: blobs2d}\naxes:\n  method: [mountain, subtractive]\nseeds: [0]\n"
    (tmp_path / "s.yaml").write_text(spec)
    r = cli("batch", "s.yaml", "--results", "r.jsonl", "--json")
    assert r.code == 0 and r.json["ran"] == 2 and r.json["failed"] == 0, r.stdout


def test_output_options_are_refused_by_the_library_too():
    with pytest.raises(InputError, match="do not write files of their own") as e:
        parse_spec({"job": "posegraph", "params": {"write": "x.g2o"}})
    assert e.value.field == "params.write"

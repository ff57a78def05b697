"""Write the kept hostile files of ``tests/fuzz/corpus/FORMAT/`` (run once; the files are committed).

    python tests/fuzz/make_corpus.py

Each file is one class of issue 16's campaign, made from the format's valid file in
``corpus/valid/``: strings where numbers belong, ragged arrays, 400-digit integers, deep nesting,
1e308 coordinates, long CSV lines, bad batch records, a YAML alias bomb, a singular camera
matrix, ... Files that cannot be kept (a directory, a 300-character name, files of 10 MB) are made
at test time by :mod:`tests.fuzz.hostile`.
"""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from tests.fuzz.hostile import CORPUS, VALID, json_mutant  # noqa: E402


def _json(name: str) -> Any:
    return json.loads((VALID / name).read_text())


def _put(fmt: str, name: str, data: str | bytes) -> None:
    d = CORPUS / fmt
    d.mkdir(parents=True, exist_ok=True)
    (d / name).write_bytes(data.encode() if isinstance(data, str) else data)


def _npz(arrays: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def main() -> None:
    he = _json("handeye.json")
    for name, path, value in [
        ("hand_pose_is_a_string.json", ("hand_poses", 0), '"identity"'),
        ("hand_poses_ragged.json", ("hand_poses", 1), "[[1, 0, 0, 0], [0, 1, 0]]"),
        ("int_400_digits.json", ("hand_poses", 0, 0, 3), "9" * 400),
        ("coordinate_1e308.json", ("hand_poses", 2, 1, 3), "1e308"),
        ("nan_literal.json", ("hand_poses", 2, 1, 3), "NaN"),
        ("setup_is_a_number.json", ("setup",), "3"),
    ]:
        _put("handeye_json", name, json_mutant(he, path, value))
    _put("handeye_json", "deep_20k.json", "[" * 20_000 + "]" * 20_000)

    plan = _json("plan.json")
    for name, path, value in [
        ("start_is_a_string.json", ("start",), '"wide"'),
        ("obstacle_ragged.json", ("obstacles", 0), "[[2, 1], [4], [4, 5]]"),
        ("coordinates_1e308.json", ("obstacles", 1, 2), "[1e308, -1e308]"),
        ("radius_400_digits.json", ("robot_radius",), "9" * 400),
        ("obstacle_point_strings.json", ("obstacles", 2, 0), '["a", "b"]'),
        ("goal_null.json", ("goal",), "null"),
    ]:
        _put("plan_json", name, json_mutant(plan, path, value))

    maps = _json("maps.json")
    for name, path, value in [
        ("fov_deg_wide.json", ("maps", 0, "fov_deg"), '"wide"'),
        ("prior_identity.json", ("prior_T_a_b",), '"identity"'),
        ("point_view_strings.json", ("maps", 1, "point_view"), '["a"]'),
        ("points_ragged.json", ("maps", 0, "points", 1), "[1, 2]"),
        ("points_1e308.json", ("maps", 0, "points", 0), "[1e308, 1e308, 1e308]"),
        ("baseline_subnormal.json", ("maps", 0, "stereo", "baseline_m"), "1e-320"),
    ]:
        _put("maps_json", name, json_mutant(maps, path, value))

    pts = (VALID / "points.csv").read_text().splitlines()
    _put("points_csv", "coordinate_1e308.csv", "\n".join([*pts[:5], "1e308,-1e308", *pts[5:]]) + "\n")
    _put("points_csv", "strings_for_numbers.csv", "\n".join([*pts[:5], "wide,0.5", *pts[5:]]) + "\n")
    _put("points_csv", "ragged_rows.csv", "\n".join([*pts[:5], "0.1,0.2,0.3", *pts[5:]]) + "\n")
    _put("points_csv", "int_400_digits.csv", "\n".join([*pts[:5], "9" * 400 + ",1", *pts[5:]]) + "\n")
    _put("points_csv", "long_line_150k.csv", "0.5," * 37_500 + "0.5\n")
    _put("points_csv", "quote_unterminated.csv", '"0.1,0.2\n0.3,0.4\n')

    g2o = (VALID / "graph.g2o").read_text().splitlines()
    _put("g2o", "negative_id.g2o", "\n".join(["VERTEX_SE2 -5 0 0 0", *g2o]) + "\n")
    _put("g2o", "id_2_62.g2o", "\n".join([*g2o, "EDGE_SE2 0 4611686018427387904 1 0 0 1 0 0 1 0 1"]) + "\n")
    _put("g2o", "coordinate_1e308.g2o", "\n".join(["VERTEX_SE2 0 1e308 0 0", *g2o[1:]]) + "\n")
    _put("g2o", "strings_for_numbers.g2o", "\n".join([*g2o[:2], "VERTEX_SE2 9 wide 0 0", *g2o[2:]]) + "\n")
    _put("g2o", "int_400_digits.g2o", "\n".join([*g2o, f"VERTEX_SE2 {'9' * 400} 0 0 0"]) + "\n")
    _put("g2o", "edge_truncated.g2o", "\n".join([*g2o, "EDGE_SE2 0 1 0.5"]) + "\n")
    _put("g2o", "information_1e308.g2o", "\n".join([*g2o, "EDGE_SE2 2 0 0.1 0 0 1e308 0 0 1 0 1"]) + "\n")

    with np.load(VALID / "flow.npz") as z:
        flow = {k: z[k] for k in z.files}
    _put("flow_npz", "empty.npz", _npz({}))
    buf = io.BytesIO()
    np.save(buf, flow["frames"])
    _put("flow_npz", "plain_npy.npz", buf.getvalue())
    _put("flow_npz", "K_singular.npz", _npz({**flow, "K": np.zeros((3, 3))}))
    _put("flow_npz", "frames_strings.npz", _npz({**flow, "frames": np.full(flow["frames"].shape, "a")}))
    _put("flow_npz", "T_world_cam_1e308.npz", _npz({**flow, "T_world_cam": np.full((3, 4, 4), 1e308)}))
    _put("flow_npz", "frames_inf.npz", _npz({**flow, "frames": np.full(flow["frames"].shape, np.inf)}))

    valid_spec = (VALID / "spec.yaml").read_text()
    bomb = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    bomb += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]" for i in range(1, 9)]
    _put("spec_yaml", "alias_bomb.yaml", "\n".join([*bomb, "job: cluster", "params: {dataset: blobs2d}"]) + "\n")
    _put("spec_yaml", "seeds_10M.yaml", "job: cluster\nseeds: {start: 0, count: 10000000}\n")
    _put("spec_yaml", "repetitions_huge.yaml", "job: cluster\nrepetitions: " + "9" * 400 + "\n")
    _put("spec_yaml", "axis_value_bogus.yaml", "job: cluster\naxes:\n  method: [mountain, bogus]\n")
    _put("spec_yaml", "args_write.yaml", "job: posegraph\nparams: {args: ['--write', out.g2o]}\n")
    _put("spec_yaml", "write_param.yaml", "job: posegraph\nparams: {write: out.g2o}\n")
    _put("spec_yaml", "python_tag.yaml", "job: !!python/object/apply:os.system ['true']\n")
    _put("spec_yaml", "nul_bytes.yaml", valid_spec + "\x00\x00\n")

    lines = (VALID / "results.jsonl").read_text().splitlines()
    recs = [json.loads(x) for x in lines]

    def jsonl(i: int, key: str, value: str) -> str:
        bad = json_mutant(recs[i], (key,), value)
        return "\n".join([*lines[:i], bad, *lines[i + 1 :]]) + "\n"

    _put("results_jsonl", "task_id_list.jsonl", jsonl(1, "task_id", "[1, 2]"))
    _put("results_jsonl", "params_string.jsonl", jsonl(1, "params", '"wide"'))
    _put("results_jsonl", "result_number.jsonl", jsonl(2, "result", "3"))
    _put("results_jsonl", "result_int_400_digits.jsonl", jsonl(0, "result", '{"x": ' + "9" * 400 + "}"))
    _put("results_jsonl", "deep_record.jsonl", "[" * 50_000 + "]" * 50_000 + "\n")
    _put("results_jsonl", "infinity.jsonl", jsonl(0, "params", '{"method": Infinity}'))
    _put("results_jsonl", "torn_tail_only.jsonl", lines[0][:100])


if __name__ == "__main__":
    main()

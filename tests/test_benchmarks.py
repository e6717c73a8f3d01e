"""
The maintained benchmarks (``benchmarks/``, ``python -m benchmarks --list``) at a tiny size, so that none of them
rots: each script runs in a fresh process into ``tmp_path`` and writes its result file with the keys its docs
table is made from. The sizes are far too small for the numbers to mean anything, and the committed result files
and docs are never touched (a script that rewrites a docs block runs in a folder holding a copy of the docs).
"""

from __future__ import annotations

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep),
       "OMP_NUM_THREADS": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def run(script: str, *args: str, cwd: Path, limit_gib: float | None = None, timeout: int = 900) -> str:
    """Run ``benchmarks/<script>`` with ``args`` from ``cwd``; :return: its output (it must exit 0)."""

    def limit() -> None:  # an address-space limit, which the package's memory checks read
        if limit_gib is not None:
            resource.setrlimit(resource.RLIMIT_AS, (int(limit_gib * 2**30),) * 2)

    done = subprocess.run([sys.executable, str(BENCH / script), *args], cwd=cwd, env=ENV, capture_output=True,
                          text=True, timeout=timeout, preexec_fn=limit)
    output = done.stdout + done.stderr
    assert done.returncode == 0, f"{script} {' '.join(args)} failed:\n{output[-4000:]}"
    return output


@pytest.fixture
def docs_copy(tmp_path: Path) -> Path:
    """A folder holding copies of the docs pages and README that the scripts rewrite blocks of."""
    (tmp_path / "docs" / "images").mkdir(parents=True)
    for page in ("docs/benchmarks.md", "docs/findings.md", "docs/maze.md", "README.md"):
        shutil.copy(ROOT / page, tmp_path / page)
    return tmp_path


def test_the_suite_lists_every_maintained_script_its_result_file_and_docs_block():
    from benchmarks.__main__ import SUITE, table

    scripts = {p.name for p in BENCH.glob("*.py")} - {"__main__.py", "docs_block.py"}
    named = {word.removeprefix("benchmarks/") for b in SUITE for word in b.command.split()}
    named.add("metaworld_grid.py")  # run by grid_in_background.sh
    assert scripts <= named, f"benchmarks/ holds scripts the suite does not run: {sorted(scripts - named)}"
    for bench in SUITE:
        committed = bench.result.split()[-1].rstrip(")")
        assert (ROOT / committed).is_file(), f"{bench.name}: {committed} is not committed"
    page = (ROOT / "docs" / "benchmarks.md").read_text()
    for block in ("step-cost", "metaworld-budgets", "metaworld-budget-grid", "claims-table"):
        assert f"<!-- {block}:start -->" in page and f"<!-- {block}:end -->" in page, block
    readme = (ROOT / "README.md").read_text()
    assert "<!-- claims-table:start -->" in readme and "<!-- budget-claims:start -->" in readme
    findings = (ROOT / "docs" / "findings.md").read_text()
    assert "<!-- metaworld-grid-steps65000-at65000:start -->" in findings, "every cell of the 65k grid"
    listed = subprocess.run([sys.executable, "-m", "benchmarks", "--list"], cwd=ROOT, env=ENV, capture_output=True,
                            text=True, timeout=60)
    assert listed.returncode == 0 and listed.stdout.strip() == table()
    assert all(f"| {b.name} |" in listed.stdout for b in SUITE)


def test_learning_check(tmp_path):
    out = tmp_path / "learning.json"
    run("pendulum_learning.py", "--methods", "rank2reward", "--seeds", "0", "--steps", "150", "--workers", "1",
        "--demos", "2", "--ranker-steps", "5", "--eval-episodes", "1", "--disc-train-freq", "100",
        "--out", str(out), cwd=tmp_path)
    result = json.loads(out.read_text())
    assert set(result["reference"]) == {"random", "expert"}
    (row,) = result["rows"]
    assert row["method"] == "rank2reward" and {"mean_return", "gap_closed", "ranker_loss", "alpha"} <= set(row)


def test_overhead(tmp_path):
    out = tmp_path / "overhead.json"
    run("overhead.py", "--steps", "120", "--repeats", "1", "--train-freq", "100", "--relabel-size", "1000",
        "--ranker-steps", "5", "--out", str(out), cwd=tmp_path)
    result = json.loads(out.read_text())
    assert {"plain", "rank2reward", "ratio"} <= set(result["sac_steps_per_second"])
    assert [(r["n_envs"], r["ranking_cached"]) for r in result["relabel"]] == [(1, True), (4, True), (1, False),
                                                                              (4, False)]
    assert all(r["best_seconds_of_3"] > 0 for r in result["relabel"])


def test_video_io(tmp_path):
    out = tmp_path / "video_io.json"
    run("video_io.py", "--videos", "3", "--frames", "8", "--decode-videos", "2", "--fit-steps", "2",
        "--out", str(out), cwd=tmp_path)
    result = json.loads(out.read_text())
    assert {"pyav_frames_per_second", "reader_frames_per_second", "ratio_best"} <= set(result)
    assert result["fit"]["frames"] == 24 and result["fit"]["peak_rss_bytes"] > 0


def test_video_io_lerobot(tmp_path):
    out = tmp_path / "video_io_lerobot.json"
    run("video_io.py", "--lerobot", "--videos", "2", "--frames", "6", "--out", str(out), cwd=tmp_path)
    assert json.loads(out.read_text()), "rows of frames/s per codec and layout"


def test_reward_video_cost_and_stills(tmp_path):
    out = tmp_path / "reward_video_cost.json"
    run("reward_video_cost.py", "--repeats", "1", "--steps", "200", "--eval-freq", "100", "--eval-episodes", "1",
        "--episodes", "1", "--out", str(out), cwd=tmp_path)
    result = json.loads(out.read_text())
    assert result["per_evaluation"]["frames"] == 200 and len(result["side_by_side"]["cpu_seconds_with"]) == 1
    assert 0 < result["default_rate"]["cpu_share_of_run_time"] < 1
    import imageio.v3 as iio
    import numpy as np

    video = tmp_path / "video.mp4"
    iio.imwrite(video, np.zeros((5, 32, 48, 3), np.uint8), fps=5)
    run("reward_video_stills.py", str(video), "--out", str(tmp_path / "stills.png"), "--stills", "2", cwd=tmp_path)
    assert iio.imread(tmp_path / "stills.png").shape[:2] == (2 * 32 + 6, 48)


def test_camera_transfer(tmp_path):
    pytest.importorskip("metaworld")
    result = tmp_path / "camera_transfer.json"
    command = ("camera_transfer.py", "--tasks", "reach-v3", "--variants", "corner2", "mix+long", "--seeds", "0",
               "--episodes", "5", "--steps", "5", "--size", "32", "--root", str(tmp_path / "root"),
               "--result", str(result))
    run(*command, cwd=tmp_path)
    first = json.loads(result.read_text())
    assert [(r["task"], r["variant"], r["seed"]) for r in first["cells"]] == [("reach-v3", "corner2", 0),
                                                                            ("reach-v3", "mix+long", 0)]
    videos = tmp_path / "root" / "videos" / "reach-v3"
    mixed = {p.name for p in (videos / "mix" / "train").glob("*.mp4")}  # both recordings' training videos
    assert mixed == {p.name for source in ("plain", "jitter") for p in (videos / source / "train").glob("*.mp4")}
    assert len(mixed) > len(list((videos / "plain" / "train").glob("*.mp4")))
    assert {"a_training_camera", "b_held_out_jitter", "c_corner3"} <= set(first["table"][0])
    # a machine whose ROOT is gone: the committed result file's cells are taken, nothing recorded or fitted anew
    shutil.rmtree(tmp_path / "root")
    run(*command, cwd=tmp_path)
    assert json.loads(result.read_text())["cells"] == first["cells"]
    assert not (tmp_path / "root" / "videos").exists()


def test_phone_clips(tmp_path):
    """Under a 6 GiB address-space limit, so that `--size 1080` is refused on any machine, as it was here."""
    out = tmp_path / "phone_clips.json"
    run("phone_clips.py", "--steps", "1", "--clip-frames", "10", "--out", str(out), cwd=tmp_path, limit_gib=6)
    result = json.loads(out.read_text())
    for case in ("no_size", "no_size_trimmed"):
        assert result[case]["exit_code"] == 0 and result[case]["peak_rss_gib"] > 0, result[case]
    assert result["size_1080"]["exit_code"] != 0 and "--size" in result["size_1080"]["error"]


def test_reward_quality_and_the_step_cost_on_its_ranker(docs_copy):
    """Both need Meta-World's camera; the step cost takes the ranker and videos reward_quality.py makes."""
    pytest.importorskip("metaworld")
    root = docs_copy / "reward_quality"
    run("reward_quality.py", "--tasks", "reach-v3", "--episodes", "6", "--other-episodes", "2", "--steps", "2",
        "--root", str(root), cwd=docs_copy)
    (row,) = json.loads((root / "results-bce.json").read_text())
    assert row["task"] == "reach-v3" and {"voc_mean", "voc_std", "pearson_t_mean"} <= set(row["test"])
    assert row["corner3"]["n_videos"] == 2
    out = docs_copy / "step_cost.json"
    run("step_cost.py", "--ranker", str(root / "rankers" / "reach-v3-bce"), "--expert",
        str(root / "videos" / "reach-v3" / "train"), "--steps", "30", "--learning-starts", "10",
        "--relabel-sizes", "300", "--frames-relabel-sizes", "300", "--smoke", "--out", str(out), cwd=docs_copy)
    result = json.loads(out.read_text())
    assert len(result["throughput"]) == 7 and set(result["breakdown"]) == {"trunk", "frames"}
    assert set(result["relabel_seconds"]) == {"trunk", "trunk 32x256", "trunk 16x256", "frames"}
    assert set(result["fresh_ms"]) == {"trunk", "trunk 32x256", "trunk 16x256"} and "300" in result["fresh_ms"]["trunk"]
    page = (docs_copy / "docs" / "benchmarks.md").read_text()
    assert "reach-v3, 30 SAC steps each" in page, "the step-cost block of the docs' copy is rewritten"


@pytest.mark.parametrize("parts", [("format", "index", "rss"), ("ddp", "voc")], ids=["store", "ddp-voc"])
def test_scale(tmp_path, parts):
    if "voc" in parts:
        pytest.importorskip("metaworld")  # the reward-quality part records reach-v3 videos
    out = tmp_path / "scale.json"
    run("scale.py", "--only", *parts, "--scratch", str(tmp_path / "scratch"), "--root", str(tmp_path / "root"),
        "--out", str(out), "--format-frames", "400", "--format-reads", "300", "--index-videos", "2",
        "--index-frames", "8", "--rss-sizes", "400", "--rss-steps", "2", "--ddp-frames", "400", "--ddp-steps", "2",
        "--ddp-repeats", "1", "--voc-episodes", "6", "--voc-steps", "2", cwd=tmp_path)
    result = json.loads(out.read_text())
    assert set(parts) <= set(result)
    if "format" in parts:  # zarr is compared where it is installed (ZARR_PATH); the store and a memory map always
        assert all("frames_per_s" in result["format"]["methods"][how] for how in ("pread", "mmap")), result["format"]
        assert "peak_rss_tree_gib" in result["rss"]["rows"][0] and result["index"]
    else:
        assert result["ddp"] and "voc_difference" in result["voc"]


def test_maze(tmp_path):
    out, figure = tmp_path / "maze.json", tmp_path / "maze.png"
    run("maze.py", "--methods", "rank2reward", "--seeds", "0", "--steps", "150", "--demos", "2", "--ranker-steps",
        "5", "--eval-episodes", "1", "--disc-freq", "100", "--out", str(out), "--figure", str(figure),
        "--work-dir", str(tmp_path / "work"), cwd=tmp_path)
    result = json.loads(out.read_text())
    assert {"config", "runs", "summary"} <= set(result) and figure.stat().st_size > 1000


def test_grid_budgets_and_a_report_from_the_committed_cells(docs_copy):
    """The grid's own tests are tests/test_grid_script.py; here its two quick commands, on a copy of the cells."""
    results = docs_copy / "results" / "metaworld"
    shutil.copytree(ROOT / "benchmarks" / "results" / "metaworld", results)
    common = ["--root", str(docs_copy / "root"), "--results", str(results)]
    run("budget_grid.py", "--results", str(results), cwd=docs_copy)
    budgets = json.loads((results.parent / "metaworld_budgets.json").read_text())
    assert budgets, "the calibration's table of each task's budget"
    run("metaworld_grid.py", "--report", "--steps", "65000", "--tasks", "reach-v3", "--methods", "env",
        "rank2reward+horizon", "gail+horizon", *common, cwd=docs_copy)
    report = json.loads((results.parent / "metaworld_steps65000_at65000.json").read_text())
    assert report["budget"] == 65000 and report["cells"]
    assert "<!-- metaworld-budgets:start -->" in (docs_copy / "docs" / "benchmarks.md").read_text()


def _cell(folder: Path, returns: list[float], success: list[float], stopped: bool = False,
          disc_acc: tuple[float, float] | None = None) -> None:
    """A finished cell's eval.csv and result.json: one evaluation every 5000 steps (``disc_acc``: D's accuracy on
    expert and policy frames at each, as a learned reward's cell has)."""
    folder.mkdir(parents=True)
    steps = 5000 * len(returns)
    header = "timesteps,success_final,success_any,true_return"
    header += ",disc_acc_expert,disc_acc_policy" if disc_acc else ""
    extra = f",{disc_acc[0]},{disc_acc[1]}" if disc_acc else ""
    rows = [f"{5000 * (i + 1)},0.0,{s},{r}{extra}" for i, (r, s) in enumerate(zip(returns, success, strict=True))]
    (folder / "eval.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    (folder / "result.json").write_text(json.dumps({"final": {"timesteps": steps},
                                                    **({"stopped_at_success": steps} if stopped else {})}))


def test_the_budget_grid_judges_each_task_at_its_budget_against_gail_the_oracle_and_its_own_best(docs_copy):
    """Made-up cells on hammer (budget 15k, the calibration's first evaluation at 0.8): rank2reward ahead of gail
    beyond the spread, at the oracle's success, and it keeps its goal; on drawer-open (budget not set) nothing."""
    results = docs_copy / "results" / "metaworld"
    _cell(results / "steps300000/hammer-v3/env+sbx+stop0.8/seed0", [100, 300, 900], [0.0, 0.3, 0.9], stopped=True)
    for seed in (1, 2):
        _cell(results / f"steps15000/hammer-v3/env+sbx/seed{seed}", [100, 300, 800 + seed], [0.0, 0.5, 0.8])
    for seed in range(3):
        _cell(results / f"steps15000/hammer-v3/rank2reward+horizon+sbx+overlap/seed{seed}", [200, 600, 1000 + seed],
              [0.2, 1.0, 0.9], disc_acc=(0.9, 0.7 + 0.1 * seed))
        _cell(results / f"steps15000/hammer-v3/gail+horizon+sbx+overlap/seed{seed}", [100, 100, 200 + 10 * seed],
              [0.0, 0.6, 0.1])
    run("budget_grid.py", "--results", str(results), cwd=docs_copy)
    (hammer,) = json.loads((results.parent / "metaworld_budget_grid.json").read_text())["tasks"]
    assert hammer["task"] == "hammer-v3" and hammer["budget"] == 15000 and hammer["paper"] == "ahead"
    assert hammer["methods"]["env+sbx"]["seeds"] == [0, 1, 2], "seed 0 of the oracle: the calibration run"
    assert hammer["against_gail"] == "ahead" and hammer["oracle_share_met"] is True
    assert hammer["keeps_goal"] is True, "0.9 at the last evaluation of a best 1.0"
    assert hammer["methods"]["gail+horizon+sbx+overlap"]["best_success_any"] == [0.6] * 3
    readme = (docs_copy / "README.md").read_text()
    claims = readme[readme.index("<!-- budget-claims:start -->"):readme.index("<!-- budget-claims:end -->")]
    assert "| hammer-v3 | 15,000 | ahead | ahead |" in claims and "drawer-open-v3" in claims  # listed as not run
    assert (docs_copy / "docs" / "images" / "metaworld_budget_hammer-v3.png").stat().st_size > 1000
    rows = {line.split(" | ")[2]: line for line in (docs_copy / "docs" / "benchmarks.md").read_text().splitlines()
            if line.startswith("| hammer-v3 | 15,000 |") and line.count("|") == 11}
    assert rows["rank2reward+horizon+sbx+overlap"].endswith("| 0.90 / 0.80 |"), "D's accuracy, mean over seeds"
    assert rows["env+sbx"].endswith("| — |"), "the oracle has no D"
    # gail loses its goal: 0.1 at the last evaluation of a best 0.6; the keeping target counts rank2reward's only
    (results / "steps15000/hammer-v3/rank2reward+horizon+sbx+overlap/seed0/eval.csv").write_text(
        "timesteps,success_final,success_any,true_return\n5000,0,0.2,200\n10000,0,1.0,600\n15000,0,0.1,1000\n")
    run("budget_grid.py", "--results", str(results), cwd=docs_copy)
    (hammer,) = json.loads((results.parent / "metaworld_budget_grid.json").read_text())["tasks"]
    assert hammer["keeps_goal"] is False, "(0.1 + 0.9 + 0.9) / 3 < 0.8 x 1.0"
    page = (docs_copy / "docs" / "benchmarks.md").read_text()
    assert "(lost on hammer-v3): missed." in page, "all three seeds in: the verdict is final"
    # with a seed of rank2reward still to come, the same loss is a verdict so far
    (results / "steps15000/hammer-v3/rank2reward+horizon+sbx+overlap/seed2/result.json").unlink()
    run("budget_grid.py", "--results", str(results), cwd=docs_copy)
    page = (docs_copy / "docs" / "benchmarks.md").read_text()
    assert "(lost on hammer-v3 (2 of 3 seeds)): missed so far." in page
    # one seed of rank2reward: compared with nothing, the oracle's share included
    (results / "steps15000/hammer-v3/rank2reward+horizon+sbx+overlap/seed1/result.json").unlink()
    run("budget_grid.py", "--results", str(results), cwd=docs_copy)
    (hammer,) = json.loads((results.parent / "metaworld_budget_grid.json").read_text())["tasks"]
    assert "oracle_share_met" not in hammer and "against_gail" not in hammer
    assert "on >= 3 of the four: 0 of 0 judged (none): open." in (docs_copy / "docs" / "benchmarks.md").read_text()

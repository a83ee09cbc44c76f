"""monsterpp.jobs.shards: torchrun's environment, the blocks of work per rank, devices and threads, summaries and
the per-item result store; and one 2-process torchrun job on CPU (gloo) running predict (pairs and a bag),
evaluate and mvs --all --fuse against single-process runs, and a bag run killed mid-way then resumed."""

from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from monsterpp.core.device import resolve_device
from monsterpp.core.distributed import ProcessGroup, ShardEnv, threads_per_rank
from monsterpp.core.errors import InputError
from monsterpp.jobs.shards import ResultStore, RunSummary, shard, shard_range

REPO = Path(__file__).resolve().parents[2]
TINY = str(REPO / "src" / "monsterpp" / "weights" / "monsterpp_tiny.safetensors")


# ------------------------------------------------------------------------------------------ units
def test_env_from_torchrun_variables():
    env = ShardEnv.from_environ({"RANK": "3", "WORLD_SIZE": "4", "LOCAL_RANK": "1", "LOCAL_WORLD_SIZE": "2"})
    assert (env.rank, env.world_size, env.local_rank, env.local_world_size) == (3, 4, 1, 2)
    assert env.distributed and not env.is_main
    assert ShardEnv.from_environ({}) == ShardEnv(0, 1, 0, 1) and not ShardEnv().distributed
    with pytest.raises(InputError, match="RANK 2 / WORLD_SIZE 2"):
        ShardEnv.from_environ({"RANK": "2", "WORLD_SIZE": "2"})
    with pytest.raises(InputError, match="must be integers"):
        ShardEnv.from_environ({"RANK": "x"})


@pytest.mark.parametrize("n", [0, 1, 5, 10, 11])
@pytest.mark.parametrize("world", [1, 2, 3, 4])
def test_blocks_cover_every_item_once_in_order(n, world):
    blocks = [list(shard_range(n, r, world)) for r in range(world)]
    assert sum(blocks, []) == list(range(n))                       # each item exactly once, in order
    assert max(map(len, blocks)) - min(map(len, blocks)) <= 1
    items = [f"p{i}" for i in range(n)]
    assert shard(items, ShardEnv(1 % world, world)) == [items[i] for i in blocks[1 % world]]


def test_threads_per_rank_divides_the_cores_or_takes_the_setting():
    cores = len(os.sched_getaffinity(0))
    assert threads_per_rank(ShardEnv(0, 4, 0, 2), {}) == max(1, cores // 2)
    assert threads_per_rank(ShardEnv(0, 64, 0, 64), {}) == 1
    assert threads_per_rank(ShardEnv(0, 2, 0, 2), {"MONSTERPP_THREADS": "3"}) == 3
    with pytest.raises(InputError, match="MONSTERPP_THREADS must be a positive integer"):
        threads_per_rank(ShardEnv(0, 2, 0, 2), {"MONSTERPP_THREADS": "0"})


def test_device_under_torchrun(monkeypatch):
    before = torch.get_num_threads()
    try:
        assert resolve_device("cpu", ShardEnv()) == torch.device("cpu")
        assert torch.get_num_threads() == before                       # outside torchrun: untouched
        monkeypatch.setenv("MONSTERPP_THREADS", "1")
        if not torch.cuda.is_available():
            assert resolve_device("auto", ShardEnv(1, 2, 1, 2)) == torch.device("cpu")
            assert torch.get_num_threads() == 1
            with pytest.raises(InputError, match="sees no CUDA GPU"):
                resolve_device("cuda", ShardEnv(1, 2, 1, 2))
        else:
            assert resolve_device("auto", ShardEnv(0, 2, 0, 1)) == torch.device("cuda:0")
    finally:
        torch.set_num_threads(before)


def test_summary_merges_ranks_and_says_what_happened():
    a = RunSummary(done=2, skipped=1, failed=[("x", "bad")])
    b = RunSummary(done=3)
    m = RunSummary.merge([a, b])
    assert (m.done, m.skipped, m.failed, m.total) == (5, 1, [("x", "bad")], 7)
    assert m.line("pair") == "done 5, skipped 1 (complete already), failed 1 of 7 pairs"
    assert ProcessGroup(ShardEnv()).gather(a) == [a]                  # one rank: local


def test_result_store_round_trip_and_refusals(tmp_path):
    from monsterpp.io.formats import FormatError

    store = ResultStore(str(tmp_path / "r"))
    pred = np.arange(12, dtype=np.float32).reshape(3, 4)
    assert not store.has(7)
    store.save(7, "scene/a", pred, 0.25)
    assert store.has(7) and os.listdir(store.folder) == ["00000007.npz"]  # no temporary left
    value, dt = store.load(7, "scene/a")
    np.testing.assert_array_equal(value, pred)
    assert dt == 0.25
    with pytest.raises(FormatError, match="holds the result of scene/a, not scene/b"):
        store.load(7, "scene/b")
    with pytest.raises(FormatError, match="00000008.npz is missing"):
        store.load(8)


# ------------------------------------------------------------------------------------------ torchrun
def _env():
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "src") + os.pathsep + str(REPO / "tests") + os.pathsep + env.get("PYTHONPATH", "")
    env["OMP_NUM_THREADS"] = "1"
    env.pop("MONSTERPP_WEIGHTS", None)
    for k in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "LOCAL_WORLD_SIZE"):
        env.pop(k, None)
    return env


TORCHRUN = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"]


def _kill_tree(pid):
    """SIGKILL ``pid`` and every process below it (torchrun starts its workers in sessions of their own), as
    a preempted node loses them all at once."""
    children = {}
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = open(stat).read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        children.setdefault(int(fields[1]), []).append(int(stat.split("/")[2]))
    tree, todo = [], [pid]
    while todo:
        p = todo.pop()
        tree.append(p)
        todo += children.get(p, [])
    for p in tree:
        try:
            os.kill(p, signal.SIGKILL)
        except ProcessLookupError:
            pass


def _bag_messages(path):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(path)]) as r:
        for c, t, raw in r.messages():
            msg = r.deserialize(raw, c.msgtype)
            img = msg.image if hasattr(msg, "image") else msg
            arr = np.frombuffer(np.asarray(img.data, np.uint8).tobytes(), "<f4").reshape(img.height, img.width)
            out.setdefault(c.topic, []).append((t, msg.header.frame_id, arr))
    return out


def _assert_same_bag(got, want):
    assert sorted(got) == sorted(want)
    for topic in want:
        assert [(t, f) for t, f, _ in got[topic]] == [(t, f) for t, f, _ in want[topic]], topic  # once each, in order
        for (_, _, a), (_, _, b) in zip(got[topic], want[topic]):
            np.testing.assert_allclose(a, b, rtol=1e-3, atol=1e-3)


@pytest.fixture(scope="module")
def job(tmp_path_factory):
    """Inputs, single-process references, a killed torchrun run and one 2-rank torchrun job."""
    pytest.importorskip("rosbags", reason="the bag part needs rosbags")
    pytest.importorskip("cv2", reason="the evaluation part needs OpenCV")
    from monsterpp import cli
    from monsterpp.io.formats import write_image
    from monsterpp.mvs.synthetic import write_synthetic_colmap
    from monsterpp.testing.bags import stereo_frames, stereo_sequence_bag
    import monsterpp.testing.layouts as F

    tmp = tmp_path_factory.mktemp("shards")
    bag, _ = stereo_sequence_bag(str(tmp / "a_mcap"), "ros2-mcap", n=6, h=64, w=64, cx=31.5, cy=31.5,
                                 compression="storage")
    kbag, _ = stereo_sequence_bag(str(tmp / "k.bag"), "ros1", n=16, h=64, w=64, cx=31.5, cy=31.5, seed=5)
    for side in ("left", "right"):
        os.makedirs(tmp / "pairs" / side)
    for k, (left, right) in enumerate(stereo_frames(5, 64, 64, seed=9)):
        write_image(tmp / "pairs" / "left" / f"{k:03d}.png", left)
        write_image(tmp / "pairs" / "right" / f"{k:03d}.png", right)
    kitti, _ = F.make_kitti(str(tmp / "kitti"), 2015, n=3, h=64, w=96)
    scene = write_synthetic_colmap(str(tmp / "scene"), 4, 70, 100, seed=2)
    cam = ["--left-topic", "/cam/left/image_raw", "--right-topic", "/cam/right/image_raw"]
    w = ["--weights", TINY, "--iters", "2"]

    def commands(o):
        return [
            ["predict", *w, "--bag", bag, *cam, "--out-bag", str(o / "a_out")],
            ["predict", *w, "--left", str(tmp / "pairs" / "left"), "--right", str(tmp / "pairs" / "right"),
             "--out", str(o / "pairs")],
            ["evaluate", *w, "--dataset", "kitti2015", "--root", kitti, "--device", "auto", "--no-progress",
             "--out", str(o / "eval.json")],
            ["mvs", "--colmap", scene["colmap"], "--images", scene["images"], "--method", "planesweep", "--all",
             "--fuse", "--num-views", "3", "--num-depths", "16", "--max-dim", "60", "--no-progress",
             "--out", str(o / "mvs")],
        ]

    ref = tmp / "ref"
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # as each rank here (2 cores, 2 ranks)
    try:
        for argv in commands(ref) + [["predict", *w, "--bag", kbag, *cam, "--out-bag", str(ref / "k_out.bag")]]:
            assert cli.main(argv) == 0, argv
    finally:
        torch.set_num_threads(threads)

    # a sharded bag run, killed (SIGKILL, the whole job) once the first pairs are spooled
    run = tmp / "run"
    kill_cmd = TORCHRUN + ["-m", "monsterpp", "predict", *w, "--bag", kbag, *cam, "--out-bag", str(run / "k_out.bag")]
    proc = subprocess.Popen(kill_cmd, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None and len(glob.glob(str(run / "k_out.bag.parts" / "*.spool"))) < 2:
        time.sleep(0.02)
    _kill_tree(proc.pid)
    killed_log = proc.communicate()[0].decode(errors="replace")
    spooled = len(glob.glob(str(run / "k_out.bag.parts" / "*.spool")))
    assert not os.path.exists(run / "k_out.bag"), "the killed run finished before the kill"

    cmds = commands(run) + [["predict", *w, "--bag", kbag, *cam, "--out-bag", str(run / "k_out.bag"),
                             "--skip-existing"]]
    (tmp / "commands.json").write_text(json.dumps(cmds))
    p = subprocess.run(TORCHRUN + [str(REPO / "tests" / "_support" / "shard_worker.py"), str(tmp / "commands.json"),
                                   str(tmp / "status")], env=_env(), capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    statuses = [json.loads((tmp / f"status.rank{r}.json").read_text()) for r in (0, 1)]
    return dict(tmp=tmp, ref=ref, run=run, out=p.stdout, err=p.stderr, statuses=statuses, killed_log=killed_log,
                spooled=spooled, bag=bag, kbag=kbag)


def test_every_command_succeeds_on_both_ranks(job):
    assert job["statuses"] == [[0] * 5, [0] * 5]


def test_sharded_bag_equals_one_process_and_each_pair_once(job):
    _assert_same_bag(_bag_messages(job["run"] / "a_out"), _bag_messages(job["ref"] / "a_out"))
    assert "monsterpp: done 6, skipped 0 (complete already), failed 0 of 6 pairs by 2 ranks" in job["out"]
    assert not os.path.exists(str(job["run"] / "a_out") + ".parts")
    assert not [p for p in os.listdir(job["run"]) if p.startswith(".")]          # no temporary bag left


def test_sharded_pairs_equal_one_process(job):
    from monsterpp.io.formats import read_pfm

    names = sorted(os.listdir(job["ref"] / "pairs"))
    assert sorted(os.listdir(job["run"] / "pairs")) == names and len(names) == 5 * 3   # .pfm .png _color.png
    for n in names:
        if n.endswith(".pfm"):
            np.testing.assert_allclose(read_pfm(job["run"] / "pairs" / n), read_pfm(job["ref"] / "pairs" / n),
                                       atol=1e-3)
    assert "monsterpp: done 5, skipped 0 (complete already), failed 0 of 5 pairs by 2 ranks" in job["out"]


def test_sharded_evaluate_metrics_equal_one_process(job):
    got = json.loads((job["run"] / "eval.json").read_text())
    want = json.loads((job["ref"] / "eval.json").read_text())
    assert got["n_samples"] == want["n_samples"] == 3
    assert [p["name"] for p in got["per_image"]] == [p["name"] for p in want["per_image"]]  # dataset order
    assert got["metrics"].keys() == want["metrics"].keys() and len(want["metrics"]) > 5
    for k, v in want["metrics"].items():
        assert f"{got['metrics'][k]:.4f}" == f"{v:.4f}", k                # to the printed digit
    assert not os.path.exists(str(job["run"] / "eval.json") + ".parts")   # no --skip-existing: not kept


def test_sharded_mvs_fuses_on_rank_0_like_one_process(job):
    from monsterpp.io.formats import read_pfm

    ref, run = job["ref"] / "mvs", job["run"] / "mvs"
    depths = sorted(p for p in os.listdir(ref) if p.endswith(".pfm") and "_conf" not in p)
    assert len(depths) == 4
    for n in depths:
        np.testing.assert_allclose(read_pfm(run / n), read_pfm(ref / n), rtol=1e-5, atol=1e-6)
    assert (run / "fused.ply").read_bytes() == (ref / "fused.ply").read_bytes()
    assert "monsterpp: done 4, skipped 0 (complete already), failed 0 of 4 views by 2 ranks" in job["out"]


def test_killed_run_resumes_with_nothing_duplicated_or_truncated(job):
    run = job["run"]
    assert job["spooled"] >= 2, job["killed_log"]  # the kill came after the first pairs were spooled...
    # ...and left no bag: the resumed run wrote it once, every pair once, in stamp order
    got, want = _bag_messages(run / "k_out.bag"), _bag_messages(job["ref"] / "k_out.bag")
    _assert_same_bag(got, want)
    assert len(got["/monsterpp/disparity"]) == 16
    line = next(ln for ln in job["out"].splitlines() if "of 16 pairs by 2 ranks" in ln)
    skipped = int(line.split("skipped ")[1].split()[0])
    assert skipped >= 2 and f"done {16 - skipped}," in line
    assert not os.path.exists(str(run / "k_out.bag") + ".parts")

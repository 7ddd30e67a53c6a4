"""DDP on CPU (gloo): metrics pooled over ranks with an empty shard, the non-finite-loss flag, a 2-rank smoke
run."""

import json
import os
import signal
import socket
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

ROOT = Path(__file__).resolve().parents[1]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fake_batch(n: int, matched: bool, seed: int):
    g = torch.Generator().manual_seed(seed)
    d = torch.nn.functional.normalize(torch.randn(1, n, 3, generator=g), dim=-1)
    out = SimpleNamespace(
        direction=d,
        width=torch.rand(1, n, generator=g),
        score=torch.rand(1, n, generator=g),
        kappa=torch.rand(1, n, generator=g) + 0.1,
        log_evidence=torch.randn(1, n, generator=g),
        total_uncertainty=torch.rand(1, n, generator=g),
    )
    tg = SimpleNamespace(
        matched=torch.full((1, n), matched),
        baseline=torch.nn.functional.normalize(d + 0.3, dim=-1),
        width=torch.rand(1, n, generator=g),
    )
    return out, tg


def _metrics_worker(rank: int, port: int, queue) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=2)
    try:
        from vmfcontact.lit.module import EvalMetrics, all_ranks_any

        torch.manual_seed(0)
        m = EvalMetrics(with_flow=True, fractions=None)
        out, tg = _fake_batch(16, matched=rank == 0, seed=rank)  # rank 1's shard has no matched contact
        m.update(out, tg)
        vals, _ = m.compute()
        # a non-finite loss on rank 1 only: both ranks learn of it
        flag = all_ranks_any(torch.tensor(rank == 1))
        queue.put((rank, vals, flag))
    finally:
        dist.destroy_process_group()


def test_eval_metrics_pool_over_ranks_with_an_empty_shard():
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    port = _free_port()
    procs = [ctx.Process(target=_metrics_worker, args=(r, port, queue)) for r in range(2)]
    for p in procs:
        p.start()
    got = {}
    try:
        for _ in range(2):
            rank, vals, flag = queue.get(timeout=90)
            got[rank] = (vals, flag)
    finally:
        for p in procs:
            p.join(timeout=30)
            if p.is_alive():
                p.kill()
    assert all(p.exitcode == 0 for p in procs)
    (v0, f0), (v1, f1) = got[0], got[1]
    assert f0 is True
    assert f1 is True
    # the same pooled numbers on both ranks, defined although rank 1 saw no matched contact
    from vmfcontact.lit.module import EvalMetrics

    single = EvalMetrics(with_flow=True, fractions=None)
    for r in range(2):
        single.update(*_fake_batch(16, matched=r == 0, seed=r))
    ref, _ = single.compute()
    for k, v in ref.items():
        assert v0[k] == pytest.approx(v, rel=1e-5, nan_ok=True), k
        assert v1[k] == pytest.approx(v, rel=1e-5, nan_ok=True), k
    assert v0["angle_deg"] == v0["angle_deg"]
    assert v0["score_ap"] == v0["score_ap"]  # not NaN


def _without_grasps(src: Path, dst: Path, which: str) -> Path:
    """A copy of the scene directory ``src`` in which scene file ``which`` has no grasp (no matched
    contact)."""
    import shutil

    import numpy as np

    shutil.copytree(src, dst)
    z = dict(np.load(dst / which))
    np.savez(dst / which, **{k: (v[:0] if k.startswith("grasp_") else v) for k, v in z.items()})
    return dst


def test_ddp_two_gloo_ranks_train_validate_test_and_write_once(smoke_data, tmp_path):
    """trainer=ddp_cpu: 2 CPU ranks across the pre-training switch (flow and folding join at step 2), the
    plateau scheduler on the synchronised val/loss, a validation shard without grasps on rank 1 (validation
    is the distributed evaluation; the test and OOD sets are evaluated once, by rank zero); files written
    once."""
    from vmfcontact.data.datamodule import SceneDataModule

    splits = SceneDataModule(smoke_data["id"], None, val_fraction=0.25, test_fraction=0.25)  # smoke's
    splits.setup("fit")
    val = splits.splits["val"]
    assert len(val) == 2  # one scene per rank: rank 1 (the second, DistributedSampler without shuffling)
    id_dir = _without_grasps(Path(smoke_data["id"]), tmp_path / "id", val[1].name)
    run_dir = tmp_path / "run"
    cmd = [
        sys.executable,
        "train.py",
        "experiment=smoke",
        "trainer=ddp_cpu",
        "encoder=pointnext",
        "loss=bayes",
        "recon=true",
        "logger=none",
        "max_steps=4",
        "pretrain_steps=2",
        "optim.scheduler=plateau",
        "trainer.check_val_every_n_epoch=1",
        f"data.data_dir={id_dir}",
        f"data.ood_dir={smoke_data['ood']}",
        "data.generate=null",
        f"hydra.run.dir={run_dir}",
    ]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "offline", "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        cmd,
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        log, _ = proc.communicate(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # both ranks: the children share the session
        log, _ = proc.communicate()
        pytest.fail(f"2-rank DDP run hung (killed after 300 s):\n{log[-3000:]}")
    assert proc.returncode == 0, log[-4000:]
    assert "GLOBAL_RANK: 1" in (run_dir / "train_ddp_process_1.log").read_text()  # a second rank really ran
    saved = json.loads((run_dir / "metrics.json").read_text())
    assert saved["global_step"] == 4
    # validation pooled over both ranks: defined although rank 1's shard held no matched contact
    assert saved["val"]["angle_deg"] is not None
    # the test and OOD sets, evaluated by rank zero alone (eval.json's numbers)
    assert saved["ood"]["angle_deg"] is not None
    assert saved["ood"]["log_evidence"] is not None
    assert saved["test"]["angle_deg"] is not None
    evaluated = json.loads((run_dir / "eval.json").read_text())
    assert saved["test"]["angle_deg"] == evaluated["test"]["angle_deg"]
    # rank zero alone writes and prints: one summary, one OOD line, no temporaries left by racing writers
    assert log.count("metrics:    ") == 1, log[-3000:]
    assert log.count("OOD AUROC") == 1, log[-3000:]
    assert (run_dir / "config.yaml").is_file()
    assert (run_dir / "eval.json").is_file()
    assert list((run_dir / "plots").glob("sparsification_step*.png"))
    assert not [p for p in run_dir.rglob("*") if ".tmp" in p.name]


def test_resumable_sampler_shards_the_epoch_over_ranks():
    from vmfcontact.data.datamodule import ResumableSampler

    n, bs = 7, 2
    shards = [ResumableSampler(n, bs, seed=3, num_replicas=2, rank=r) for r in range(2)]
    perm = shards[0].permutation(0)
    a, b = (list(s) for s in shards)
    assert len(a) == len(b) == 4
    assert {i for i, _ in a + b} == set(range(n))  # padded by one repeat
    assert [i for i, _ in a] == list(perm[0::2])
    assert [i for i, _ in b] == [*perm[1::2], perm[0]]
    assert shards[0].batches_per_epoch == 2  # this rank's batches: step 3 is batch 1 of epoch 1 on every rank
    resumed = list(ResumableSampler(n, bs, 3, start_step=lambda: 3, num_replicas=2, rank=1))
    assert resumed == [(int(i), 1) for i in np.resize(shards[1].permutation(1), 8)[1::2][2:]]
    with pytest.raises(ValueError, match="rank 2"):
        ResumableSampler(n, bs, 3, num_replicas=2, rank=2)


def test_ddp_finds_unused_parameters_only_for_models_with_a_flow_or_folding_head(tmp_path):
    """Flow and FoldingNet parameters get no gradient before pretrain_steps: DDP must look for unused ones."""
    from test_train import compose_cfg

    from vmfcontact.checkpoint import build_model
    from vmfcontact.train import strategy_setup

    for loss, recon, expect in (("bayes", "false", True), ("nll", "true", True), ("cosine", "false", False)):
        cfg = compose_cfg(
            ["experiment=smoke", "trainer=ddp_cpu", f"loss={loss}", f"recon={recon}", "logger=none"], tmp_path
        )
        kw = strategy_setup(cfg.trainer, build_model(cfg)[0])
        assert ("strategy" in kw) == expect, (loss, recon)
        if expect:
            assert kw["strategy"]._ddp_kwargs.get("find_unused_parameters") is True
    cfg = compose_cfg(
        ["experiment=smoke", "loss=bayes", "logger=none"], tmp_path
    )  # single process: untouched
    assert strategy_setup(cfg.trainer, build_model(cfg)[0]) == {}

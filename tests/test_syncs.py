"""Host synchronisations of a paper-scale forward and train step, counted on the meta device.

A ``TorchDispatchMode`` counts the ops that read a device tensor on the host (``aten._local_scalar_dense``,
behind ``.item()``, ``bool()``, ``int()``, ``float()``; ``nonzero``, ``equal``, ``unique``, ``masked_select``)
and answers each host read as the no-error case (``all`` -> True, else False / 0), so the forward runs on
the meta device at B = 8, N = 20000 without memory or compute: the path a GPU takes (dense ball query,
PyTorch FPS). Before issue 17: 421 (PointNeXt-B), 1067 (PointNet++), 421 (SPoTr) per forward.
"""

import collections
import weakref

import pytest
import torch
from test_train import compose_cfg
from torch.utils._python_dispatch import TorchDispatchMode

from vmfcontact.checkpoint import build_model
from vmfcontact.ops import ball_query
from vmfcontact.ops._checks import trusted_inputs

SYNC_OPS = (
    "aten::_local_scalar_dense",
    "aten::nonzero",
    "aten::equal",
    "aten::unique",
    "aten::_unique",
    "aten::masked_select",
    "aten::repeat_interleave",
)


class SyncCounter(TorchDispatchMode):
    """Counts host-synchronising ops (``.syncs``: name -> count) and all ops (``.ops``)."""

    def __init__(self) -> None:
        super().__init__()
        self.syncs: collections.Counter = collections.Counter()
        self.ops = 0
        self._made: dict[int, tuple] = {}  # id(tensor) -> (weakref, producing op), for the answers

    @property
    def total(self) -> int:
        return sum(self.syncs.values())

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        self.ops += 1
        name = func.name()
        if name.startswith(SYNC_OPS):
            self.syncs[name] += 1
            if func is torch.ops.aten._local_scalar_dense.default:
                t = args[0]
                made = self._made.get(id(t))
                src = made[1] if made and made[0]() is t else ""
                return ("::all" in src) if t.dtype == torch.bool else (0.0 if t.is_floating_point() else 0)
        out = func(*args, **(kwargs or {}))
        if isinstance(out, torch.Tensor):
            self._made[id(out)] = (weakref.ref(out), name)
        return out


def _paper_model(encoder, tmp_path):
    cfg = compose_cfg(
        [f"encoder={encoder}", "loss=bayes", "recon=true", "logger=none", "pretrain_steps=0"], tmp_path
    )
    return cfg, build_model(cfg)


@pytest.mark.parametrize("encoder", ["pointnext", "pointnet2", "spotr"])
def test_a_paper_scale_forward_syncs_once(encoder, tmp_path):
    _, (model, _) = _paper_model(encoder, tmp_path)
    model = model.to("meta").eval()
    xyz, normals = torch.empty(8, 20000, 3, device="meta"), torch.empty(8, 20000, 3, device="meta")
    counter = SyncCounter()
    with counter, torch.no_grad():
        out = model(xyz, normals)
    assert out.log_evidence.shape == (8, 2000)
    assert counter.ops > 10_000  # the forward really ran through the counter
    assert counter.total == 1, dict(
        counter.syncs
    )  # the check of the user's xyz (NaN/inf) at the encoder's entry


def test_a_paper_scale_train_step_syncs_a_handful(tmp_path):
    from vmfcontact.lit import VmfContactModule

    cfg, (model, objective) = _paper_model("pointnext", tmp_path)
    module = VmfContactModule(model, objective).to("meta").train()
    b, n, g = 8, 20000, 300
    m = "meta"
    batch = {
        "points": torch.empty(b, n, 3, device=m),
        "normals": torch.empty(b, n, 3, device=m),
        "point_object_ids": torch.empty(b, n, dtype=torch.long, device=m),
        "gt_points": torch.empty(b, 8192, 3, device=m),
        "center": torch.empty(b, 3, device=m),
        "rotation": torch.empty(b, 3, 3, device=m),
        "scene_index": torch.empty(b, dtype=torch.long, device=m),
        "grasp_mask": torch.empty(b, g, dtype=torch.bool, device=m),
        **{f"grasp_{k}": torch.empty(b, g, 3, device=m) for k in ("contacts", "baselines", "approaches")},
        "grasp_widths": torch.empty(b, g, device=m),
    }
    step = SyncCounter()
    with step:
        loss, parts, _, _ = module.step_loss(batch)  # forward with flow and folding, every loss term
        loss.backward()
    assert {"flow", "reconstruction", "baseline", "score"} <= set(parts)
    assert step.total == 1, dict(step.syncs)  # the input check; the losses run on the model's own tensors
    guard = SyncCounter()
    with guard:
        module.on_before_optimizer_step(None)  # the non-finite-gradient guard: one fused test
    assert guard.total == 1, dict(guard.syncs)
    # with the non-finite-loss test of training_step, 3 per train step (was 230-415 for the gradient check
    # alone)


def test_value_checks_stay_at_user_facing_calls():
    xyz = torch.rand(1, 64, 3)
    xyz[0, 3, 0] = float("nan")
    with pytest.raises(ValueError, match="xyz contains NaN or inf"):
        ball_query(xyz, xyz[:, :4], 0.1, 4)
    with trusted_inputs():
        ball_query(xyz, xyz[:, :4], 0.1, 4)  # inside a validated caller: no value check (no host sync)
    with pytest.raises(ValueError, match="xyz contains NaN or inf"):
        ball_query(xyz, xyz[:, :4], 0.1, 4)  # the context does not leak


def test_fps_cuda_graph_backend_needs_a_cuda_tensor():
    from vmfcontact.ops import farthest_point_sample

    with pytest.raises(ValueError, match="backend='cuda_graph' needs a CUDA tensor, got one on cpu"):
        farthest_point_sample(torch.rand(1, 16, 3), 4, backend="cuda_graph")
    # auto on CPU is unchanged (fpsample or the loop): equal to the reference
    from vmfcontact.ops import farthest_point_sample_reference

    xyz = torch.rand(2, 300, 3, generator=torch.Generator().manual_seed(1))
    assert torch.equal(farthest_point_sample(xyz, 40), farthest_point_sample_reference(xyz, 40))

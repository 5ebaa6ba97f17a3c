"""Which loss moves CAMP's LSTM: gradient norms of L_DP, L_VQ and L_rec + lambda_cons L_cons.

For a fitted CAMP and its training demos, draws head batches as the finetuning stage does (whole
episodes through the LSTM, ``batch_size`` steps from them) and prints, averaged over the
batches, each loss and the norm of its gradient on the LSTM's parameters. In the paper's
finetuning the LSTM gets ``L_DP + L_VQ`` only; ``rec_weight`` adds the reconstruction term.

    python scripts/memory_gradients.py --policy <camp model folder> --demos <demos.h5> \
        [--episodes 64] [--batches 8] [--out grads.json]
"""

from __future__ import annotations

import json
from pathlib import Path

import click
import torch


def gradient_norms(est, episodes, batches: int = 8, seed: int = 0) -> dict[str, float]:
    """Mean loss and LSTM-gradient norm of each term over ``batches`` finetuning-style batches."""
    from camp.data.flat import build_flat_data
    from camp.policies.camp.training import MemoryTrainer
    from camp.training import MetricLogger

    net, cfg, spec = est.model_, dict(est.config_), est.spec_
    if getattr(net, "memory", None) is None:
        raise click.UsageError(f"{type(est).__name__} has no memory; pass a CAMP model")
    data = build_flat_data(list(episodes), spec["obs"], spec["lowdim_keys"], spec["image_keys"],
                           est.normalizer_, cfg["horizon"], cfg["n_obs_steps"], net,
                           torch.device("cpu"))
    trainer = MemoryTrainer(net, data, cfg, seed, MetricLogger(None, []), False, None)
    params = net.memory_parameters()
    for p in net.parameters():
        p.requires_grad_(True)
    net.train()

    def norm(loss: torch.Tensor) -> float:
        if not loss.requires_grad:  # a constant (L_VQ without a quantizer)
            return 0.0
        grads = torch.autograd.grad(loss, params, retain_graph=True, allow_unused=True)
        return float(torch.sqrt(sum((g ** 2).sum() for g in grads if g is not None)))

    sums: dict[str, float] = {}
    for _ in range(batches):
        (hs, sidx, smask), pos, h = trainer.episode_batch()
        code, loss_vq, _ = net.memory_code(h)
        cond = net.condition(trainer._history_features(pos, False), code)
        loss_dp = net.head.loss(data.chunks[pos], cond, trainer.gen)
        rec, cons = trainer._memory_losses(hs, sidx, smask)
        loss_rec = rec + float(cfg["lambda_cons"]) * cons
        for name, loss in (("dp", loss_dp), ("vq", loss_vq), ("rec", loss_rec)):
            sums[f"loss_{name}"] = sums.get(f"loss_{name}", 0.0) + float(loss.detach()) / batches
            sums[f"grad_{name}"] = sums.get(f"grad_{name}", 0.0) + norm(loss) / batches
    return sums


@click.command()
@click.option("--policy", "policies", multiple=True, required=True, type=click.Path(exists=True))
@click.option("--demos", required=True, type=click.Path(exists=True))
@click.option("--episodes", default=64, show_default=True, help="demos to draw batches from")
@click.option("--batches", default=8, show_default=True)
@click.option("--out", type=click.Path(), default=None, help="write the figures as JSON")
def main(policies, demos, episodes, batches, out):
    from camp import CAMP
    from camp.data.trajectory import load_dataset

    torch.manual_seed(0)
    eps = list(load_dataset(demos, episodes=episodes))
    report = {}
    for path in policies:
        figures = gradient_norms(CAMP.load(path), eps, batches)
        report[str(path)] = figures
        click.echo(f"{Path(path).name}: " + "   ".join(
            f"L_{k} {figures[f'loss_{k}']:.3g} |grad| {figures[f'grad_{k}']:.3g}"
            for k in ("dp", "vq", "rec"))
            + f"   |grad VQ| / |grad DP| {figures['grad_vq'] / figures['grad_dp']:.3g}")
    if out:
        Path(out).write_text(json.dumps({"demos": str(demos), "episodes": episodes,
                                         "batches": batches, "models": report}, indent=2))


if __name__ == "__main__":
    main()

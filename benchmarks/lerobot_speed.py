"""Speed of LeRobot's Diffusion Policy and ACT at given sizes (run in a venv with lerobot).

Not imported by the project: ``benchmarks/policy_speed.py --lerobot-python PY`` runs this file
with that interpreter (lerobot 0.4.4 needs torch < 2.11, the project's venv has 2.13) and
passes the sizes of its own DP and ACT, so both libraries are measured in one run at the same
sizes. It prints one JSON object per policy: ``train_ms`` (one optimizer step as
``lerobot-train`` takes it: forward, backward, gradient clipping at 10, the policy's optimizer
preset), ``predict_ms`` (``select_action`` per env step at batch 1, amortized over an episode,
the action queue as LeRobot runs it) and ``params``.

Inputs are state-only and Push-T-shaped: ``observation.state`` (2-D) and
``observation.environment_state`` (3-D; LeRobot's DP and ACT need one of images or an
environment state), 2-D actions, already normalized (LeRobot 0.4 normalizes in processors
outside the policy, so the policy itself sees normalized tensors, as here).
"""

from __future__ import annotations

import argparse
import json

import torch

from timing import mean_time


def _features(state_dim: int, env_dim: int, action_dim: int):
    from lerobot.configs.types import FeatureType, PolicyFeature

    inputs = {"observation.state": PolicyFeature(type=FeatureType.STATE, shape=(state_dim,)),
              "observation.environment_state": PolicyFeature(type=FeatureType.ENV,
                                                             shape=(env_dim,))}
    return inputs, {"action": PolicyFeature(type=FeatureType.ACTION, shape=(action_dim,))}


def _measure(policy, batch: dict, obs_steps: int, train_steps: int, episode: int) -> dict:
    opt = policy.config.get_optimizer_preset().build(policy.get_optim_params())

    def train_step() -> None:
        loss, _ = policy.forward(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(policy.parameters(), 10.0)
        opt.step()

    policy.train()
    train_ms = 1e3 * mean_time(train_step, train_steps)
    policy.eval()
    obs = {"observation.state": torch.zeros(1, batch["observation.state"].shape[-1]),
           "observation.environment_state": torch.zeros(
               1, batch["observation.environment_state"].shape[-1])}

    def episode_steps() -> None:
        policy.reset()
        with torch.inference_mode():
            for _ in range(episode):
                policy.select_action(dict(obs))

    predict_ms = 1e3 * mean_time(episode_steps, 3, warmup=1) / episode
    params = sum(p.numel() for p in policy.parameters())
    return {"train_ms": train_ms, "predict_ms": predict_ms, "params": params}


def diffusion(sizes: dict, state_dim: int, env_dim: int, action_dim: int, batch: int,
              train_steps: int, episode: int) -> dict:
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    inputs, outputs = _features(state_dim, env_dim, action_dim)
    cfg = DiffusionConfig(input_features=inputs, output_features=outputs,
                          n_obs_steps=sizes["n_obs_steps"], horizon=sizes["horizon"],
                          n_action_steps=sizes["n_action_steps"], down_dims=tuple(sizes["down_dims"]),
                          kernel_size=sizes["kernel_size"], n_groups=sizes["n_groups"],
                          diffusion_step_embed_dim=sizes["step_embed_dim"],
                          num_train_timesteps=sizes["num_train_timesteps"],
                          noise_scheduler_type="DDIM",
                          num_inference_steps=sizes["num_inference_steps"], device="cpu")
    policy = DiffusionPolicy(cfg)
    t, h = sizes["n_obs_steps"], sizes["horizon"]
    data = {"observation.state": torch.randn(batch, t, state_dim),
            "observation.environment_state": torch.randn(batch, t, env_dim),
            "action": torch.rand(batch, h, action_dim) * 2 - 1,
            "action_is_pad": torch.zeros(batch, h, dtype=torch.bool)}
    return _measure(policy, data, t, train_steps, episode)


def act(sizes: dict, state_dim: int, env_dim: int, action_dim: int, batch: int,
        train_steps: int, episode: int) -> dict:
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy

    inputs, outputs = _features(state_dim, env_dim, action_dim)
    cfg = ACTConfig(input_features=inputs, output_features=outputs,
                    chunk_size=sizes["horizon"], n_action_steps=sizes["n_action_steps"],
                    dim_model=sizes["dim_model"], n_heads=sizes["n_heads"],
                    dim_feedforward=sizes["dim_feedforward"],
                    n_encoder_layers=sizes["n_encoder_layers"],
                    n_decoder_layers=sizes["n_decoder_layers"],
                    n_vae_encoder_layers=sizes["n_vae_encoder_layers"],
                    latent_dim=sizes["latent_dim"], dropout=sizes["dropout"],
                    kl_weight=sizes["kl_weight"], pretrained_backbone_weights=None,
                    device="cpu")
    policy = ACTPolicy(cfg)
    h = sizes["horizon"]
    data = {"observation.state": torch.randn(batch, state_dim),
            "observation.environment_state": torch.randn(batch, env_dim),
            "action": torch.rand(batch, h, action_dim) * 2 - 1,
            "action_is_pad": torch.zeros(batch, h, dtype=torch.bool)}
    return _measure(policy, data, 1, train_steps, episode)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", required=True, help="JSON: {'dp': {...}, 'act': {...}}")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--train-steps", type=int, default=20)
    ap.add_argument("--episode", type=int, default=96)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    import lerobot

    sizes = json.loads(args.sizes)
    common = dict(state_dim=2, env_dim=3, action_dim=2, train_steps=args.train_steps,
                  episode=args.episode)
    for name, fn in (("dp", diffusion), ("act", act)):
        out = fn(sizes[name], batch=sizes[name]["batch_size"], **common)
        print(json.dumps({"policy": name, "lerobot": lerobot.__version__,
                          "torch": torch.__version__, **out}), flush=True)


if __name__ == "__main__":
    main()

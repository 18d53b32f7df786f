"""The PyTorch eager-CPU baseline for `cargo bench --bench learner`.

Performs the identical SAC update the burn learner does (RLPD/HIL-SERL shapes): 2 critic steps
(ensemble of 2, MLP 256x2 with LayerNorm + tanh on [state, action], clipped-min soft Bellman
target with a Polyak-averaged target ensemble), then 1 actor step (tanh-Gaussian, mean-ensemble
Q) and 1 temperature step, batch 256, Adam(3e-4, eps 1e-8).

Two formulations of the same maths (`--formulation`):
- `separate`: each critic its own nn.Sequential, Adam's default per-parameter loop;
- `batched`: what a PyTorch engineer would write for speed, the ensemble's weights stacked
  ([E, in, out]) and run as one batched matmul per layer (`torch.baddbmm`), LayerNorm over the
  stacked activations, the actor and temperature as before, every Adam `fused=True` (one
  kernel over all parameters; `--adam foreach` for the multi-tensor path instead).
`--check` runs one critic step of both from the same weights and batch and asserts the losses
and updated weights agree.

`--device cuda` runs it on a CUDA GPU (the baseline for burn's cuda and wgpu backends), the
clock synchronised with the GPU at both ends.

Prints one line: `updates_per_s <float>`.
"""

import argparse
import math
import time

import torch
import torch.nn as nn


def mlp(inp, hidden):
    layers = []
    for h in hidden:
        layers += [nn.Linear(inp, h), nn.LayerNorm(h), nn.Tanh()]
        inp = h
    return nn.Sequential(*layers)


class Actor(nn.Module):
    def __init__(self, s, a, hidden):
        super().__init__()
        self.trunk = mlp(s, hidden)
        self.mean = nn.Linear(hidden[-1], a)
        self.log_std = nn.Linear(hidden[-1], a)

    def forward(self, x):
        h = self.trunk(x)
        log_std = self.log_std(h).clamp(-20.0, 2.0)
        return self.mean(h), log_std


class Critic(nn.Module):
    def __init__(self, s, a, hidden):
        super().__init__()
        self.trunk = mlp(s + a, hidden)
        self.head = nn.Linear(hidden[-1], 1)

    def forward(self, s, a):
        return self.head(self.trunk(torch.cat([s, a], dim=1)))


class BatchedCritics(nn.Module):
    """E critics of [state, action] -> 256 -> 256 -> 1 (LayerNorm + tanh), weights stacked."""

    def __init__(self, members, s, a, hidden):
        super().__init__()
        dims = [s + a, *hidden]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        self.norm_weights = nn.ParameterList()
        self.norm_biases = nn.ParameterList()
        for inp, out in zip(dims[:-1], dims[1:]):
            layer = [nn.Linear(inp, out) for _ in range(members)]
            self.weights.append(nn.Parameter(torch.stack([l.weight.T for l in layer]).detach().clone()))
            self.biases.append(nn.Parameter(torch.stack([l.bias[None, :] for l in layer]).detach().clone()))
            self.norm_weights.append(nn.Parameter(torch.ones(members, 1, out)))
            self.norm_biases.append(nn.Parameter(torch.zeros(members, 1, out)))
        heads = [nn.Linear(hidden[-1], 1) for _ in range(members)]
        self.head_weight = nn.Parameter(torch.stack([h.weight.T for h in heads]).detach().clone())
        self.head_bias = nn.Parameter(torch.stack([h.bias[None, :] for h in heads]).detach().clone())
        self.members = members

    @torch.no_grad()
    def load_separate(self, critics):
        for i, c in enumerate(critics):
            linears = [m for m in c.trunk if isinstance(m, nn.Linear)]
            norms = [m for m in c.trunk if isinstance(m, nn.LayerNorm)]
            for k, (lin, norm) in enumerate(zip(linears, norms)):
                self.weights[k][i].copy_(lin.weight.T)
                self.biases[k][i, 0].copy_(lin.bias)
                self.norm_weights[k][i, 0].copy_(norm.weight)
                self.norm_biases[k][i, 0].copy_(norm.bias)
            self.head_weight[i].copy_(c.head.weight.T)
            self.head_bias[i, 0].copy_(c.head.bias)

    def forward(self, s, a):
        """[E, B, 1]: every member's Q."""
        x = torch.cat([s, a], dim=1).expand(self.members, -1, -1)
        for w, b, g, beta in zip(self.weights, self.biases, self.norm_weights, self.norm_biases):
            x = torch.baddbmm(b, x, w)
            x = torch.tanh(nn.functional.layer_norm(x, x.shape[-1:]) * g + beta)
        return torch.baddbmm(self.head_bias, x, self.head_weight)


def sample(mean, log_std):
    eps = torch.randn_like(mean)
    u = mean + log_std.exp() * eps
    log_prob = (-0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(1, keepdim=True)
    log_prob -= (2 * (math.log(2) - u - nn.functional.softplus(-2 * u))).sum(1, keepdim=True)
    return torch.tanh(u), log_prob


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--state-dim", type=int, default=24)
    p.add_argument("--action-dim", type=int, default=6)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--updates", type=int, default=60)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--formulation", choices=["separate", "batched"], default="separate")
    p.add_argument("--adam", choices=["fused", "foreach"], default="fused", help="the batched formulation's Adam path")
    p.add_argument("--check", action="store_true", help="assert the two formulations compute the same critic step")
    p.add_argument("--device", default="cpu", help="where tensors live: cpu, or cuda for the GPU baseline")
    args = p.parse_args()
    if args.device != "cpu":
        if args.device.startswith("cuda") and not torch.cuda.is_available():
            raise SystemExit(f"--device {args.device}: this PyTorch sees no CUDA GPU")
        torch.set_default_device(args.device)
    if args.threads > 0:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    s_dim, a_dim, b, hidden = args.state_dim, args.action_dim, args.batch, [256, 256]
    actor = Actor(s_dim, a_dim, hidden)
    critics = nn.ModuleList([Critic(s_dim, a_dim, hidden) for _ in range(2)])
    targets = nn.ModuleList([Critic(s_dim, a_dim, hidden) for _ in range(2)])
    targets.load_state_dict(critics.state_dict())
    log_alpha = torch.tensor([math.log(0.01)], requires_grad=True)
    opt_a = torch.optim.Adam(actor.parameters(), lr=3e-4, eps=1e-8)
    opt_c = torch.optim.Adam(critics.parameters(), lr=3e-4, eps=1e-8)
    opt_t = torch.optim.Adam([log_alpha], lr=3e-4, eps=1e-8)
    gamma, tau, target_entropy = 0.98, 0.005, -a_dim / 2

    def batch():
        return (torch.randn(b, s_dim), torch.rand(b, a_dim) * 2 - 1, torch.rand(b, 1), torch.randn(b, s_dim),
                (torch.rand(b, 1) < 0.05).float())

    if args.check:
        check(s_dim, a_dim, b, hidden, gamma)
        return
    if args.formulation == "batched":
        time_updates(batched_update(actor, s_dim, a_dim, hidden, log_alpha, opt_a, opt_t, batch, gamma, tau, target_entropy, args.adam), args)
        return

    def update():
        for _ in range(2):
            s, a, r, s2, d = batch()
            with torch.no_grad():
                m, ls = actor(s2)
                a2, lp2 = sample(m, ls)
                q2 = torch.min(targets[0](s2, a2), targets[1](s2, a2))
                y = r + gamma * (1 - d) * (q2 - log_alpha.exp() * lp2)
            loss = sum(((c(s, a) - y) ** 2).mean() for c in critics) / 2
            opt_c.zero_grad(set_to_none=True)
            loss.backward()
            opt_c.step()
            with torch.no_grad():
                for pt, po in zip(targets.parameters(), critics.parameters()):
                    pt.mul_(1 - tau).add_(po, alpha=tau)
        actor_and_temperature_step(actor, s, lambda a_pi: (critics[0](s, a_pi) + critics[1](s, a_pi)) / 2, critics, log_alpha, opt_a, opt_t, target_entropy)

    time_updates(update, args)


def time_updates(update, args):
    """Prints the updates/s of `update` over `args.updates` calls after `args.warmup`."""
    for _ in range(args.warmup):
        update()
    synchronize(args.device)
    start = time.perf_counter()
    for _ in range(args.updates):
        update()
    # A GPU runs the updates asynchronously: the clock stops when they have run, not when queued.
    synchronize(args.device)
    print(f"updates_per_s {args.updates / (time.perf_counter() - start):.3f}")


def synchronize(device):
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def actor_and_temperature_step(actor, s, mean_q, critics, log_alpha, opt_a, opt_t, target_entropy):
    """One actor step on the ensemble's mean Q (critics frozen), then one temperature step."""
    m, ls = actor(s)
    a_pi, lp = sample(m, ls)
    critics.requires_grad_(False)
    q = mean_q(a_pi)
    critics.requires_grad_(True)
    actor_loss = (log_alpha.exp().detach() * lp - q).mean()
    opt_a.zero_grad(set_to_none=True)
    actor_loss.backward()
    opt_a.step()
    t_loss = log_alpha.exp() * (-lp.detach() - target_entropy).mean()
    opt_t.zero_grad(set_to_none=True)
    t_loss.backward()
    opt_t.step()


def adam(params, path):
    return torch.optim.Adam(params, lr=3e-4, eps=1e-8, **({"fused": True} if path == "fused" else {"foreach": True}))


def batched_update(actor, s_dim, a_dim, hidden, log_alpha, opt_a, opt_t, batch, gamma, tau, target_entropy, path):
    critics = BatchedCritics(2, s_dim, a_dim, hidden)
    targets = BatchedCritics(2, s_dim, a_dim, hidden)
    targets.load_state_dict(critics.state_dict())
    opt_c = adam(critics.parameters(), path)
    opt_a = adam(actor.parameters(), path)
    opt_t = adam([log_alpha], path)
    critic_params, target_params = list(critics.parameters()), list(targets.parameters())

    def update():
        for _ in range(2):
            s, a, r, s2, d = batch()
            with torch.no_grad():
                m, ls = actor(s2)
                a2, lp2 = sample(m, ls)
                q2 = targets(s2, a2).min(dim=0).values
                y = r + gamma * (1 - d) * (q2 - log_alpha.exp() * lp2)
            loss = ((critics(s, a) - y) ** 2).mean(dim=(1, 2)).sum() / 2
            opt_c.zero_grad(set_to_none=True)
            loss.backward()
            opt_c.step()
            with torch.no_grad():
                torch._foreach_lerp_(target_params, critic_params, tau)
        actor_and_temperature_step(actor, s, lambda a_pi: critics(s, a_pi).mean(dim=0), critics, log_alpha, opt_a, opt_t, target_entropy)

    return update


def check(s_dim, a_dim, b, hidden, gamma):
    """One critic step of each formulation from the same weights, batch and target: the losses
    and the stepped weights agree to float tolerance."""
    separate = nn.ModuleList([Critic(s_dim, a_dim, hidden) for _ in range(2)])
    batched = BatchedCritics(2, s_dim, a_dim, hidden)
    batched.load_separate(separate)
    s, a, y = torch.randn(b, s_dim), torch.rand(b, a_dim) * 2 - 1, torch.randn(b, 1)
    q_sep = torch.stack([c(s, a) for c in separate])
    q_bat = batched(s, a)
    assert torch.allclose(q_sep, q_bat, atol=1e-5), (q_sep - q_bat).abs().max()
    loss_sep = sum(((c(s, a) - y) ** 2).mean() for c in separate) / 2
    loss_bat = ((batched(s, a) - y) ** 2).mean(dim=(1, 2)).sum() / 2
    for loss, params in ((loss_sep, separate.parameters()), (loss_bat, batched.parameters())):
        opt = torch.optim.Adam(params, lr=3e-4, eps=1e-8)
        loss.backward()
        opt.step()
    assert abs(loss_sep.item() - loss_bat.item()) < 1e-5 * max(1.0, abs(loss_sep.item()))
    stepped = BatchedCritics(2, s_dim, a_dim, hidden)
    stepped.load_separate(separate)
    for got, want in zip(batched.parameters(), stepped.parameters()):
        assert torch.allclose(got, want, atol=1e-5), (got - want).abs().max()  # lr 3e-4: within 3% of one step
    print(f"check ok: losses {loss_sep.item():.6f} and {loss_bat.item():.6f}, stepped weights equal")


if __name__ == "__main__":
    main()

"""The PyTorch eager-CPU baseline for `cargo bench --bench learner`.

Performs the identical SAC update the burn learner does (RLPD/HIL-SERL shapes): 2 critic steps
(ensemble of 2, MLP 256x2 with LayerNorm + tanh on [state, action], clipped-min soft Bellman
target with a Polyak-averaged target ensemble), then 1 actor step (tanh-Gaussian, mean-ensemble
Q) and 1 temperature step, batch 256, Adam(3e-4, eps 1e-8).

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
    args = p.parse_args()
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
        m, ls = actor(s)
        a_pi, lp = sample(m, ls)
        for c in critics:
            c.requires_grad_(False)
        q = (critics[0](s, a_pi) + critics[1](s, a_pi)) / 2
        for c in critics:
            c.requires_grad_(True)
        actor_loss = (log_alpha.exp().detach() * lp - q).mean()
        opt_a.zero_grad(set_to_none=True)
        actor_loss.backward()
        opt_a.step()
        t_loss = log_alpha.exp() * (-lp.detach() - target_entropy).mean()
        opt_t.zero_grad(set_to_none=True)
        t_loss.backward()
        opt_t.step()

    for _ in range(args.warmup):
        update()
    start = time.perf_counter()
    for _ in range(args.updates):
        update()
    print(f"updates_per_s {args.updates / (time.perf_counter() - start):.3f}")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""PyTorch reference for the trainer's speed: the same networks, batch and update
step as seg-train (crates seg-nets and seg-train), timed the same way.

Run by `cargo bench -p seg-train --bench train_step`, which passes the sizes as JSON
(--config) so both sides train the same thing; it can also run alone:

    .venv/bin/python trainer/benches/torch_ref.py --threads 2 --seconds 10

Two variants:
  mirror  the op graph of ours: hand-written cross-attention, critic ensemble as one
          [N, in, out] module with the first layer split into a state part (once per
          state) and an action part (per candidate);
  naive   what a straightforward PyTorch port would do: nn.MultiheadAttention and the
          ensemble applied to the concatenated [z, m, a] of every candidate.
Both compute the same function; prints one JSON line per (variant, algorithm).
"""

import argparse
import json
import math
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

ACTION_DIM = 3
MOTION_DIM = 3  # m = (v, dv/dt, steering angle), as seg_nets::MOTION_DIM


def mlp(sizes):
    layers = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i + 2 < len(sizes):
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class CrossAttention(nn.Module):
    def __init__(self, e, heads):
        super().__init__()
        self.q, self.k, self.v, self.o = (nn.Linear(e, e) for _ in range(4))
        self.h, self.e = heads, e

    def forward(self, query, memory):
        b, m, _ = memory.shape
        h, dh = self.h, self.e // self.h
        q = self.q(query).view(b, 1, h, dh)
        k = self.k(memory).view(b, m, h, dh)
        v = self.v(memory).view(b, m, h, dh)
        w = ((q * k).sum(-1) / math.sqrt(dh)).softmax(1).unsqueeze(-1)
        return self.o((w * v).sum(1).reshape(b, self.e))


class Encoder(nn.Module):
    def __init__(self, c, naive):
        super().__init__()
        e = c["d_model"]
        self.temp = mlp([c["l"], c["scan_hidden"], e])
        self.lstm = nn.LSTM(e, e, batch_first=True)
        self.spat = mlp([c["l"], c["scan_hidden"], e])
        self.goal = nn.Linear(3, e)
        self.naive = naive
        if naive:
            self.attn = nn.MultiheadAttention(e, c["heads"], batch_first=True)
        else:
            self.attn = CrossAttention(e, c["heads"])
        self.norm = nn.LayerNorm(e)
        self.k, self.l, self.e = c["k"], c["l"], e

    def forward(self, diffs, scan, pose):
        b = scan.shape[0]
        t = self.temp(diffs.reshape(b * (self.k - 1), self.l)).view(b, self.k - 1, self.e)
        _, (h, _) = self.lstm(t)
        f_temp = h.squeeze(0)
        f_spat = self.spat(scan)
        f_goal = self.goal(pose)
        mem = torch.stack([f_temp, f_spat], 1)
        if self.naive:
            att = self.attn(f_goal.unsqueeze(1), mem, mem, need_weights=False)[0].squeeze(1)
        else:
            att = self.attn(f_goal, mem)
        return self.norm(f_goal + att)


class Actor(nn.Module):
    def __init__(self, c, gaussian):
        super().__init__()
        self.gaussian = gaussian
        self.net = mlp([c["d_model"] + MOTION_DIM] + c["actor_hidden"] + [2 * ACTION_DIM if gaussian else ACTION_DIM])

    def act(self, x):
        out = self.net(x)
        return out[:, :ACTION_DIM].tanh() if self.gaussian else out.tanh()

    def sample(self, x):
        out = self.net(x)
        mu, log_std = out[:, :ACTION_DIM], out[:, ACTION_DIM:].clamp(-5.0, 2.0)
        eps = torch.randn_like(mu)
        u = mu + log_std.exp() * eps
        gauss = -0.5 * eps.square() - log_std - 0.5 * math.log(2 * math.pi)
        jac = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))
        return u.tanh(), (gauss - jac).sum(-1)


class Ensemble(nn.Module):
    def __init__(self, c, n, naive):
        super().__init__()
        dims = [c["d_model"] + MOTION_DIM + ACTION_DIM] + c["critic_hidden"] + [1]
        self.ws = nn.ParameterList()
        self.bs = nn.ParameterList()
        for i in range(len(dims) - 1):
            bound = 1.0 / math.sqrt(dims[i])
            self.ws.append(nn.Parameter(torch.empty(n, dims[i], dims[i + 1]).uniform_(-bound, bound)))
            self.bs.append(nn.Parameter(torch.empty(n, 1, dims[i + 1]).uniform_(-bound, bound)))
        self.n, self.sd, self.naive = n, c["d_model"] + MOTION_DIM, naive

    def forward(self, state, actions, frozen=False):
        ws = [w.detach() if frozen else w for w in self.ws]
        bs = [b.detach() if frozen else b for b in self.bs]
        b, c, _ = actions.shape
        if self.naive:
            x = torch.cat([state.unsqueeze(1).expand(b, c, self.sd), actions], 2).reshape(b * c, -1)
            h = torch.baddbmm(bs[0], x.unsqueeze(0).expand(self.n, -1, -1), ws[0]).relu()
        else:
            hs = state.matmul(ws[0][:, : self.sd]) + bs[0]
            ha = actions.reshape(b * c, ACTION_DIM).matmul(ws[0][:, self.sd :])
            h = (hs.unsqueeze(2) + ha.view(self.n, b, c, -1)).relu().view(self.n, b * c, -1)
        for i in range(1, len(ws)):
            h = torch.baddbmm(bs[i], h, ws[i])
            if i + 1 < len(ws):
                h = h.relu()
        return h.view(self.n, b, c)


class Grid:
    def __init__(self, n=(11, 11, 2)):
        self.n = n
        idx = torch.arange(n[0] * n[1] * n[2])
        i3, i2, i1 = idx % n[2], (idx // n[2]) % n[1], idx // (n[2] * n[1])
        self.table = torch.stack([2.0 * i1 / (n[0] - 1) - 1, 2.0 * i2 / (n[1] - 1) - 1, 2.0 * i3 / (n[2] - 1) - 1], 1).float()

    def project(self, a):
        a = torch.nan_to_num(a.detach(), 0.0).clamp(-1, 1)
        idx = None
        for d in range(3):
            s = self.n[d] - 1
            j = ((a[..., d] + 1) * (0.5 * s) + 0.5).floor().clamp(0, s).long()
            idx = j if idx is None else idx * self.n[d] + j
        return self.table[idx]

    def uniform(self, rows, count):
        return self.table[torch.randint(len(self.table), (rows, count))]


class Learner:
    def __init__(self, algo, c, naive):
        self.algo, self.c = algo, c
        gaussian = algo in ("sac", "sac-n")
        n = {"cql": 2, "td3-bc": 2, "sac": 2, "sac-n": c["n_critics_sac_n"]}[algo]
        self.enc = Encoder(c, naive)
        self.actor = Actor(c, gaussian)
        self.critic = Ensemble(c, n, naive)
        import copy

        self.t_enc, self.t_actor, self.t_critic = (copy.deepcopy(m) for m in (self.enc, self.actor, self.critic))
        for m in (self.t_enc, self.t_actor, self.t_critic):
            m.requires_grad_(False)
        self.log_alpha = torch.zeros(1, requires_grad=True)
        self.opts = [
            torch.optim.Adam(self.enc.parameters(), lr=c["encoder_lr"]),
            torch.optim.Adam(self.actor.parameters(), lr=c["actor_lr"]),
            torch.optim.Adam(self.critic.parameters(), lr=c["critic_lr"]),
        ]
        if gaussian:
            self.opts.append(torch.optim.Adam([self.log_alpha], lr=c["alpha_lr"]))
        self.targets, self.sources = [], []
        for t, s in ((self.t_enc, self.enc), (self.t_actor, self.actor), (self.t_critic, self.critic)):
            self.targets += list(t.parameters())
            self.sources += list(s.parameters())
        self.grid = Grid()
        self.steps = 0

    def features(self, scans, pose, motion, norm):
        k = scans.shape[1]
        diffs = (scans[:, 1:] - scans[:, :-1]) * norm["diff_inv"]
        scan = (scans[:, k - 1] - norm["scan_mean"]) * norm["scan_inv"]
        return diffs, scan, (pose - norm["pose_mean"]) * norm["pose_inv"], (motion - norm["motion_mean"]) * norm["motion_inv"]

    def update(self, b, norm):
        c, algo = self.c, self.algo
        diffs, scan, pose, motion = self.features(b["scans"], b["pose"], b["motion"], norm)
        z = self.enc(diffs, scan, pose)
        s = torch.cat([z, motion], 1)
        s_d = s.detach()
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            d2, sc2, p2, m2 = self.features(b["next_scans"], b["next_pose"], b["next_motion"], norm)
            z2 = self.t_enc(d2, sc2, p2)
            s2 = torch.cat([z2, m2], 1)
            lp2 = None
            if algo == "td3-bc":
                a2 = self.t_actor.act(s2)
                a2 = (a2 + (torch.randn_like(a2) * c["policy_noise"]).clamp(-c["noise_clip"], c["noise_clip"])).clamp(-1, 1)
            elif algo in ("sac", "sac-n"):
                a2, lp2 = self.actor.sample(s2)
            else:
                a2 = self.t_actor.act(s2)
            q2 = self.t_critic(s2, self.grid.project(a2).unsqueeze(1)).amin(0).squeeze(-1)
            if lp2 is not None:
                q2 = q2 - alpha * lp2
            y = b["reward"] + c["gamma"] * (1 - b["done"]) * q2
        a_data = b["action"].unsqueeze(1)
        n = self.critic.n
        if algo == "cql":
            nu, np_ = c["n_uniform"], c["n_policy"]
            bsz = a_data.shape[0]
            with torch.no_grad():
                a_pi = self.actor.act(s_d).unsqueeze(1)
                noise = torch.randn(bsz, np_, 3) * c["policy_noise"]
                noise[:, 0] = 0
                cands = torch.cat([a_data, self.grid.uniform(bsz, nu), self.grid.project(a_pi + noise)], 1)
            q = self.critic(s, cands)
            q_data = q[:, :, 0]
            td = (q_data - y.unsqueeze(0)).square().mean()
            lme = c["cql_tau"] * torch.logsumexp(q[:, :, 1:] / c["cql_tau"], 2) - c["cql_tau"] * math.log(nu + np_)
            critic_loss = (td + c["cql_alpha"] * (lme - q_data).mean()) * n
        else:
            q = self.critic(s, a_data).squeeze(-1)
            critic_loss = (q - y.unsqueeze(0)).square().mean() * n
        losses = [critic_loss]
        actor_step = algo != "td3-bc" or self.steps % c["policy_delay"] == 0
        if actor_step:
            if algo == "td3-bc":
                a = self.actor.act(s_d)
                q1 = self.critic(s_d, a.unsqueeze(1), frozen=True)[0].squeeze(-1)
                lam = c["td3bc_alpha"] / (q1.abs().mean().detach() + 1e-6)
                losses.append(-lam * q1.mean() + (a - b["action"]).square().mean())
            elif algo in ("sac", "sac-n"):
                a, lp = self.actor.sample(s_d)
                qa = self.critic(s_d, a.unsqueeze(1), frozen=True).amin(0).squeeze(-1)
                losses.append((alpha * lp - qa).mean())
                losses.append(-(self.log_alpha * (lp.detach() - 3.0)).mean())
            else:
                a = self.actor.act(s_d)
                losses.append(-self.critic(s_d, a.unsqueeze(1), frozen=True).amin(0).mean())
        # Diagnostics as ours logs them, every 10th step: an extra deterministic actor
        # pass and, except for CQL, Q on the projected policy action.
        bc_err = 0.0
        if self.steps % 10 == 0:
            with torch.no_grad():
                a_det = self.actor.act(s_d)
                bc_err = float((a_det - b["action"]).square().sum(-1).sqrt().mean())
                if algo != "cql":
                    float(self.critic(s_d, self.grid.project(a_det).unsqueeze(1)).mean())
        for o in self.opts:
            o.zero_grad(set_to_none=True)
        sum(losses).backward()
        for o in self.opts:
            o.step()
        if algo != "td3-bc" or actor_step:
            with torch.no_grad():
                torch._foreach_lerp_(self.targets, self.sources, c["polyak"])
        self.steps += 1
        return float(critic_loss.detach()), bc_err


def make_data(c, n_frames=1200, n=1000):
    g = torch.Generator().manual_seed(0)
    frames = torch.rand(n_frames, c["l"], generator=g) * 20
    obs_idx = torch.randint(0, n_frames - 1, (n, c["k"]), generator=g)
    return {
        "frames": frames,
        "obs_idx": obs_idx,
        "next_obs_idx": obs_idx + 1,
        "pose": torch.randn(n, 3, generator=g),
        "next_pose": torch.randn(n, 3, generator=g),
        "motion": torch.randn(n, MOTION_DIM, generator=g),
        "next_motion": torch.randn(n, MOTION_DIM, generator=g),
        "action": Grid().table[torch.randint(0, 242, (n,), generator=g)],
        "reward": torch.randn(n, generator=g),
        "done": (torch.rand(n, generator=g) < 0.01).float(),
    }


def batch(d, bsz, c):
    idx = torch.randint(0, d["action"].shape[0], (bsz,))
    stack = lambda key: d["frames"].index_select(0, d[key].index_select(0, idx).reshape(-1)).view(bsz, c["k"], c["l"])
    b = {k: d[k].index_select(0, idx) for k in ("pose", "next_pose", "motion", "next_motion", "action", "reward", "done")}
    b["scans"] = stack("obs_idx")
    b["next_scans"] = stack("next_obs_idx")
    return b


DEFAULT = {
    "k": 4, "l": 360, "scan_hidden": 128, "d_model": 64, "heads": 4,
    "actor_hidden": [256, 256], "critic_hidden": [128, 128], "n_critics_sac_n": 20,
    "batch_size": 256, "gamma": 0.95, "polyak": 0.005,
    "actor_lr": 1e-4, "critic_lr": 3e-4, "encoder_lr": 1e-5, "alpha_lr": 3e-4,
    "cql_alpha": 1.0, "cql_tau": 1.0, "n_uniform": 8, "n_policy": 2, "policy_noise": 0.2,
    "noise_clip": 0.5, "policy_delay": 2, "td3bc_alpha": 2.5,
}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--config", help="JSON with the sizes (keys as DEFAULT)")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--warmup", type=int, default=5)
    ap.add_argument("--algos", default="cql,td3-bc,sac-n")
    ap.add_argument("--variants", default="mirror,naive")
    args = ap.parse_args()
    c = dict(DEFAULT)
    if args.config:
        with open(args.config) as f:
            c.update(json.load(f))
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    d = make_data(c)
    norm = {
        "diff_inv": 1.0, "scan_mean": d["frames"].mean(0), "scan_inv": 1.0 / d["frames"].std(0).clamp_min(1e-3),
        "pose_mean": d["pose"].mean(0), "pose_inv": 1.0 / d["pose"].std(0), "motion_mean": d["motion"].mean(0),
        "motion_inv": 1.0 / d["motion"].std(0),
    }
    for variant in args.variants.split(","):
        for algo in args.algos.split(","):
            learner = Learner(algo, c, naive=(variant == "naive"))
            for _ in range(args.warmup):
                learner.update(batch(d, c["batch_size"], c), norm)
            steps, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < args.seconds:
                learner.update(batch(d, c["batch_size"], c), norm)
                steps += 1
            dt = time.perf_counter() - t0
            print(json.dumps({"impl": f"pytorch-{variant}", "algo": algo, "steps": steps, "seconds": dt,
                              "steps_per_s": steps / dt, "threads": torch.get_num_threads(),
                              "torch": torch.__version__}), flush=True)


if __name__ == "__main__":
    main()

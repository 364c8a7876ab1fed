#!/usr/bin/env python3
"""One training step of the reconstructor (docs/recon.md): proximity3d on burn 0.22
`flex` against a PyTorch reference of the same architecture, batch, inputs and
loss, both on the CPU at the same thread count, in one run.

    python3 bench/recon_step_torch.py [--config cpu|paper] [--batch 8] [--views 64] [--threads 2]

The loss is SoftIoU on the occupancy + L2 on the features of the active cells
(the decoder term runs through the frozen prior and is left out of both). The
step is forward, backward, global-norm clipping at 1.0 and AdamW.
Run `cargo build --release -p proximity3d-bench` first.
"""
import argparse, json, math, os, subprocess, sys, time

ap = argparse.ArgumentParser()
ap.add_argument("--config", default="cpu")
ap.add_argument("--batch", type=int, default=8)
ap.add_argument("--views", type=int, default=64)
ap.add_argument("--threads", type=int, default=2)
ap.add_argument("--repeats", type=int, default=5)
ap.add_argument("--torch-attention", default="both", choices=["gather", "dense", "both"],
                help="PyTorch's neighbourhood attention: gathered neighbours, dense masked N×N, or both (the faster counts)")
args = ap.parse_args()
os.environ["OMP_NUM_THREADS"] = str(args.threads)
import torch  # noqa: E402
import torch.nn as nn  # noqa: E402
import torch.nn.functional as F  # noqa: E402

torch.set_num_threads(args.threads)
# `cpu` also has the sites in the workspace frame and the cell evidence (docs/recon.md).
CFG = {
    "cpu": dict(d=64, heads=4, msa=2, fusion=4, cell=2, world=True, evidence=True),
    "paper": dict(d=384, heads=6, msa=2, fusion=6, cell=4, world=False, evidence=False),
}[args.config]
N, K, CELLS, LATENT, BANDS, LEAD, SHAPE = 100, 9, 512, 32, 6, 12, 8


def mlp(i, h, o):
    return nn.Sequential(nn.Linear(i, h), nn.ReLU(), nn.Linear(h, o))


def hemisphere_graph():
    """The hemisphere preset's 10 × 10 grid with 8-neighbourhoods (self first)."""
    nb, pad = [], []
    for a in range(10):
        for b in range(10):
            j = 10 * a + b
            lst = [j] + [10 * (a + da) + (b + db) for da in (-1, 0, 1) for db in (-1, 0, 1)
                         if (da or db) and 0 <= a + da < 10 and 0 <= b + db < 10]
            pad.append([False] * len(lst) + [True] * (K - len(lst)))
            nb.append(lst + [j] * (K - len(lst)))
    return torch.tensor(nb), torch.tensor(pad)


class ChannelAttention(nn.Module):
    def __init__(s, d):
        super().__init__()
        s.norm, s.wq, s.wk, s.wv, s.psi_m = nn.LayerNorm(d), nn.Linear(d, d), nn.Linear(d, d), nn.Linear(d, d), mlp(9, d, d)

    def forward(s, h, nb, pad, m):
        bv, n, d = h.shape
        x = s.norm(h)
        q, k, v = s.wq(x), s.wk(x), s.wv(x)
        if DENSE:
            # The same formula over all N × N pairs, non-neighbours masked.
            M = torch.einsum("jck,jkd->jcd", PLACE, m)
            sc = (q @ k.transpose(1, 2) + torch.einsum("bjd,jcd->bjc", q, M)) / math.sqrt(d) + BIAS
            a = torch.softmax(sc, -1)
            return h + a @ v + torch.einsum("bjc,jcd->bjd", a, M)
        kn = k[:, nb.reshape(-1)].reshape(bv, n, K, d) + m
        vn = v[:, nb.reshape(-1)].reshape(bv, n, K, d) + m
        sc = (q.unsqueeze(2) * kn).sum(-1) / math.sqrt(d)
        a = torch.softmax(sc.masked_fill(pad, -1e9), -1)
        return h + (a.unsqueeze(-1) * vn).sum(2)


class QueryPool(nn.Module):
    """Learned-query attention pooling, folded as in proximity3d (same function and parameters)."""

    def __init__(s, d_in, d, heads):
        super().__init__()
        s.input, s.key, s.value, s.output = nn.Linear(d_in, d), nn.Linear(d, d, bias=False), nn.Linear(d, d), nn.Linear(d, d)
        s.query = nn.Parameter(torch.randn(heads, d // heads))
        s.heads = heads

    def forward(s, hs):
        bv, n, din = hs.shape
        d = s.input.out_features
        h, dh = s.heads, d // s.heads
        kq = (s.key.weight.T.reshape(d, h, dh) * s.query.unsqueeze(0)).sum(-1)
        a = torch.softmax(hs @ (s.input.weight.T @ kq) / math.sqrt(dh), 1)
        pooled = a.transpose(1, 2) @ hs
        w_eff = (s.input.weight.T @ s.value.weight.T).reshape(din, h, dh).transpose(0, 1)
        b_eff = s.input.bias @ s.value.weight.T + s.value.bias
        v = (pooled.transpose(0, 1) @ w_eff).transpose(0, 1).reshape(bv, d) + b_eff
        return s.output(v)


class CrossBlock(nn.Module):
    def __init__(s, d, heads):
        super().__init__()
        s.n1, s.attn, s.n2, s.ff = nn.LayerNorm(d), nn.MultiheadAttention(d, heads, batch_first=True), nn.LayerNorm(d), mlp(d, 4 * d, d)

    def forward(s, x, S):
        y = s.n1(x)
        x = x + s.attn(y, S, S, need_weights=False)[0]
        return x + s.ff(s.n2(x))


def posed_sites(chi, xi):
    """χ_ij = [R̄_i x_j + b_i, R̄_i r1_j, R̄_i r2_j] with R̄_i rebuilt from ρ(R̄_i)."""
    b, v, _ = xi.shape
    x = xi.reshape(b * v, 9)
    c1, c2 = x[:, 3:6], x[:, 6:9]
    rt = torch.stack([c1, c2, torch.cross(c1, c2, dim=-1)], 1)  # rows of R̄ᵀ
    turned = (chi.reshape(1, 3 * N, 3) @ rt).reshape(b * v, N, 9)
    return turned + torch.cat([x[:, :3], torch.zeros(b * v, 6)], 1).unsqueeze(1)


def synthetic_evidence(b, v):
    """The same felt pattern as proximity3d-bench: every even channel row felt, in cell row·7919 mod 512."""
    rows = torch.arange(0, b * v * N, 2)
    dst = (rows // (v * N)) * CELLS + (rows * 7919) % CELLS
    felt = torch.zeros(b * CELLS).index_add_(0, dst, torch.ones(len(rows)))
    inv = (1.0 / felt.clamp(min=1)).unsqueeze(1)
    counts = torch.stack([torch.log1p(felt) / 4, torch.log1p(felt) / 4], -1).reshape(b, CELLS, 2)
    return rows, dst, inv, counts


class ReconNet(nn.Module):
    def __init__(s, d, heads, msa, fusion, cell, world, evidence):
        super().__init__()
        s.world = world
        s.psi_e = mlp(d + 2, d, d) if evidence else None
        s.psi_c, s.psi_g, s.psi_s = mlp(1, d, d), mlp(9, d, d), mlp(9, d, d)
        s.channel = nn.ModuleList([ChannelAttention(d) for _ in range(msa)])
        s.pool = QueryPool(2 * d, d, heads)
        s.psi_t = mlp(d + 9 * (1 + 2 * BANDS), d, d)
        s.tokens = nn.Parameter(torch.randn(1, LEAD, d) * 0.02)
        layer = nn.TransformerEncoderLayer(d, heads, 4 * d, dropout=0.0, activation="gelu", batch_first=True, norm_first=True)
        s.fusion = nn.TransformerEncoder(layer, fusion, enable_nested_tensor=False)
        s.cell_queries = nn.Parameter(torch.randn(1, CELLS, d) * 0.02)
        s.cell_pos = nn.Linear(24, d)  # the cell centres' sinusoidal encoding (4 bands × 3 axes × sin/cos)
        c = torch.stack(torch.meshgrid(*[torch.arange(8)] * 3, indexing="ij"), -1).reshape(-1, 3)[:, [2, 1, 0]]
        x = (c.float() + 0.5) / 8
        s.register_buffer("pe", torch.stack([f(math.pi * 2 ** b * x) for b in range(4) for f in (torch.sin, torch.cos)], -1)
                          .permute(0, 1, 2).reshape(CELLS, -1).unsqueeze(0))
        s.cell = nn.ModuleList([CrossBlock(d, heads) for _ in range(cell)])
        s.cell_norm, s.psi_cell = nn.LayerNorm(d), nn.Linear(d, 1 + LATENT)

    def forward(s, fields, xi, chi, delta, nb, pad, ev):
        b, v, n = fields.shape
        c = posed_sites(chi, xi) if s.world else chi
        g, sj = s.psi_g(c), s.psi_s(c)
        ms = [c.psi_m(delta) for c in s.channel]  # m_jk once per batch
        h = s.psi_c(fields.reshape(b * v, n, 1)) + g
        for c, m in zip(s.channel, ms):
            h = c(h, nb, pad, m)
        e = None
        if s.psi_e is not None:
            rows, dst, inv, counts = ev
            d = h.shape[-1]
            mean = torch.zeros(b * CELLS, d).index_add(0, dst, h.reshape(-1, d)[rows]) * inv
            e = s.psi_e(torch.cat([mean.reshape(b, CELLS, d), counts], -1))
        u = s.pool(torch.cat([h, sj.expand(b * v, n, -1)], -1)).reshape(b, v, -1)
        parts = [xi] + [f(xi * math.pi * 2 ** k) for k in range(BANDS) for f in (torch.sin, torch.cos)]
        views = s.psi_t(torch.cat([u] + [torch.cat(parts, -1)], -1))
        out = s.fusion(torch.cat([s.tokens.expand(b, -1, -1), views], 1))
        S = out[:, :SHAPE]
        x = (s.cell_queries + s.cell_pos(s.pe)).expand(b, -1, -1)
        if e is not None:
            x = x + e
        for blk in s.cell:
            x = blk(x, S)
        y = s.psi_cell(s.cell_norm(x))
        return y[..., 0], y[..., 1:]


DENSE = False
PLACE = BIAS = None


def dense_terms(nb, pad):
    place = torch.zeros(N, N, K)
    bias = torch.full((N, N), -1e9)
    for j in range(N):
        for slot in range(K):
            if not pad[j, slot]:
                place[j, nb[j, slot], slot] = 1.0
                bias[j, nb[j, slot]] = 0.0
    return place, bias


def torch_step_time():
    global PLACE, BIAS
    torch.manual_seed(0)
    b, v = args.batch, args.views
    net = ReconNet(**CFG)
    opt = torch.optim.AdamW(net.parameters(), lr=1e-4, weight_decay=0.05)
    nb, pad = hemisphere_graph()
    PLACE, BIAS = dense_terms(nb, pad)
    chi, delta = torch.randn(N, 9), torch.randn(N, K, 9)
    fields, xi = torch.rand(b, v, N) * 0.8, torch.rand(b, v, 9) * 2 - 1
    ev = synthetic_evidence(b, v)
    occ = (torch.rand(b, CELLS) < 0.15).float()
    feat = torch.rand(b, CELLS, LATENT) * 2 - 1
    times = {"forward_s": [], "backward_s": [], "clip_and_step_s": [], "step_s": []}
    for i in range(args.repeats + 2):
        t0 = time.perf_counter()
        logit, f = net(fields, xi, chi, delta, nb, pad, ev)
        p = torch.sigmoid(logit)
        iou = (1 - (p * occ).sum(1) / ((p + occ - p * occ).sum(1) + 1e-6)).mean()
        loss = iou + (((f - feat) ** 2).sum(-1) * occ).sum() / occ.sum()
        loss.item()
        t1 = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t2 = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
        opt.step()
        t3 = time.perf_counter()
        if i >= 2:
            for k, dt in zip(times, (t1 - t0, t2 - t1, t3 - t2, t3 - t0)):
                times[k].append(dt)
    med = {k: sorted(x)[len(x) // 2] for k, x in times.items()}
    med["parameters"] = sum(p.numel() for p in net.parameters())
    return med


ours = json.loads(subprocess.run(
    ["target/release/proximity3d-bench", "recon-step", "--mesh", args.config,
     "--points", str(args.batch * 1000 + args.views), "--threads", str(args.threads),
     "--repeats", str(args.repeats)], check=True, capture_output=True, text=True).stdout)
refs = {}
for mode in (["gather", "dense"] if args.torch_attention == "both" else [args.torch_attention]):
    DENSE = mode == "dense"
    refs[mode] = torch_step_time()
    print(json.dumps({"pytorch_" + mode: refs[mode]}), file=sys.stderr)
best = min(refs, key=lambda k: refs[k]["step_s"])
ref = refs[best]
summary = dict(config=args.config, batch=args.batch, views=args.views, threads=args.threads,
               torch=torch.__version__, parameters=ours["parameters"], torch_parameters=ref["parameters"],
               torch_attention=best, torch_step_s={k: r["step_s"] for k, r in refs.items()},
               ours={k: ours[k] for k in ("forward_s", "backward_s", "clip_and_step_s", "step_s")},
               pytorch={k: ref[k] for k in ("forward_s", "backward_s", "clip_and_step_s", "step_s")})
summary["ratio_step"] = ours["step_s"] / ref["step_s"]
summary["ratio_forward"] = ours["forward_s"] / ref["forward_s"]
summary["ratio_backward"] = ours["backward_s"] / ref["backward_s"]
print(json.dumps(summary))

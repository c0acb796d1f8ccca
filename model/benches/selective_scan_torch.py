"""PyTorch reference selective scan (the sequential CPU scan mamba-ssm ships as its reference),
forward + backward on the CPU, at the same shapes as `cargo bench --bench selective_scan`.

    model/benches/selective_scan_torch.sh [--shape B,K,D,N,L] [--iters N]

The math: delta = softplus(delta + bias); dA = exp(delta * A); dBu = delta * u * B;
h_l = dA_l * h_{l-1} + dBu_l; y_l = <C_l, h_l> + D * u_l, with B, C shared per direction.
"""
import argparse
import time

import torch
import torch.nn.functional as F


def scan(u, delta, a_log, b, c, d, bias):
    batch, kd, length = u.shape
    _, k, n, _ = b.shape
    delta = F.softplus(delta + bias[None, :, None])
    a = -torch.exp(a_log)
    # B and C shared by the channels of a direction: [B, K, N, L] -> [B, K*D, N, L].
    b = b.repeat_interleave(kd // k, dim=1)
    c = c.repeat_interleave(kd // k, dim=1)
    decay = torch.exp(torch.einsum("bdl,dn->bdln", delta, a))
    drive = torch.einsum("bdl,bdnl,bdl->bdln", delta, b, u)
    h = u.new_zeros(batch, kd, n)
    ys = []
    for i in range(length):
        h = decay[:, :, i] * h + drive[:, :, i]
        ys.append(torch.einsum("bdn,bdn->bd", h, c[:, :, :, i]))
    return torch.stack(ys, dim=2) + u * d[None, :, None]


def inputs(bsz, k, dch, n, length):
    kd = k * dch
    g = torch.Generator().manual_seed(0)
    r = lambda *s, lo=-1.0, hi=1.0: (torch.rand(*s, generator=g) * (hi - lo) + lo).requires_grad_()
    a_log = torch.log(torch.arange(1, n + 1, dtype=torch.float32)).repeat(kd, 1).requires_grad_()
    return [
        r(bsz, kd, length),
        r(bsz, kd, length, lo=-4.0, hi=1.0),
        a_log,
        r(bsz, k, n, length),
        r(bsz, k, n, length),
        torch.ones(kd, requires_grad=True),
        r(kd, lo=-4.0, hi=-2.0),
    ]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--shape", action="append", help="B,K,D,N,L")
    p.add_argument("--iters", type=int, default=0)
    args = p.parse_args()
    shapes = args.shape or ["1,4,128,16,256", "1,4,2048,16,7800"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads")
    for s in shapes:
        bsz, k, dch, n, length = map(int, s.split(","))
        iters = args.iters or (3 if length > 2048 else 20)
        xs = inputs(bsz, k, dch, n, length)
        times = []
        for it in range(iters + 1):
            for x in xs:
                x.grad = None
            t0 = time.perf_counter()
            y = scan(*xs)
            t1 = time.perf_counter()
            y.sum().backward()
            t2 = time.perf_counter()
            if it > 0:
                times.append((t1 - t0, t2 - t1))
        times.sort(key=lambda t: t[0] + t[1])
        fwd, bwd = times[len(times) // 2]
        print(f"{s}: forward {fwd*1e3:.3f} ms  backward {bwd*1e3:.3f} ms  total {(fwd+bwd)*1e3:.3f} ms")


if __name__ == "__main__":
    main()

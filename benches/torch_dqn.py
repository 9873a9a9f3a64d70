#!/usr/bin/env python3
"""The same DQN update and greedy decision as `cargo bench --bench agent`
(dqn/update_paper_*, dqn/decision_paper_*), in PyTorch on one CPU thread,
so the two can be compared side by side on one machine.

Not part of CI (PyTorch is large). Run:
    pip install torch --index-url <your PyTorch CPU wheel index>   # or plain `pip install torch`
    python3 benches/torch_dqn.py [--sensor localization|landmarks]

Update, as the paper defines it: sample 16 transitions from a replay memory,
target = r + 0.95 * max_a' Q(s', a') with one forward pass over 16 x 5 = 80
rows (every s' with every one-hot a'), prediction Q(s, a) over 16 rows,
loss 0.5 * mean (target - Q)^2, backward, RMSprop(lr 5e-6, rho 0.9, eps 1e-8).
Decision: Q(s, a) for the 5 actions of one state (5 rows), argmax.
"""
import argparse
import time

import torch

A = 5


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--sensor", default="localization", choices=["localization", "landmarks"])
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    dim = 6 if args.sensor == "localization" else 10
    net = torch.nn.Sequential(
        torch.nn.Linear(dim + A, 128), torch.nn.ReLU(),
        torch.nn.Linear(128, 64), torch.nn.ReLU(),
        torch.nn.Linear(64, 32), torch.nn.ReLU(),
        torch.nn.Linear(32, 1),
    )
    for p in net.parameters():
        torch.nn.init.uniform_(p, -0.05, 0.05)
    opt = torch.optim.RMSprop(net.parameters(), lr=5e-6, alpha=0.9, eps=1e-8)
    n = 100_000
    S = torch.rand(n, dim) * 2 - 1
    S2 = torch.rand(n, dim) * 2 - 1
    Acts = torch.randint(0, A, (n,))
    R = torch.rand(n) * 2 - 1
    eye = torch.eye(A)

    def update():
        idx = torch.randint(0, n, (16,))
        s, s2, a, r = S[idx], S2[idx], Acts[idx], R[idx]
        with torch.no_grad():
            x2 = torch.cat([s2.repeat_interleave(A, 0), eye.repeat(16, 1)], 1)  # 80 rows
            target = r + 0.95 * net(x2).view(16, A).max(1).values
        q = net(torch.cat([s, eye[a]], 1)).view(16)
        loss = 0.5 * ((target - q) ** 2).mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    state = torch.rand(1, dim)

    def decide():
        with torch.no_grad():
            x = torch.cat([state.expand(A, dim), eye], 1)
            return int(net(x).argmax())

    for name, fn in [("update", update), ("decision", decide)]:
        for _ in range(200):
            fn()
        count, t0 = 0, time.perf_counter()
        while time.perf_counter() - t0 < args.seconds:
            for _ in range(100):
                fn()
            count += 100
        dt = time.perf_counter() - t0
        print(f"torch {torch.__version__} 1 thread, {args.sensor}: {name}: {dt / count * 1e6:.2f} us, {count / dt:,.0f}/s")


if __name__ == "__main__":
    main()

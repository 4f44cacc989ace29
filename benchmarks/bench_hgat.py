"""Forward and forward+backward time of HGATExtractor on navigation-like entity graphs.

For each team size N, every agent sees itself, N - 1 teammates and N landmarks (E = 2N real entities),
either unpadded or padded to the entities of N_max = 15 (E_max = 30), the layout one policy uses to serve
every N: slot 0 the agent, then N_max - 1 teammate slots and N_max landmark slots, each filled from the
front, as in the MPE tasks' entity graphs. Two observation spaces: ``fixed``, whose bounds fix each slot's
group (the MPE tasks' spaces: HGAT attends group by group over each group's own slots), and ``any``, which
allows every group in every slot (HGAT scores every entity for each group and masks), with attention for
all five groups or (``groups 3``) for the three a navigation graph has. Times are medians over repeats,
in milliseconds per batch.

Usage::

    python benchmarks/bench_hgat.py [--quick] [--device cuda] [--batch-size 1024] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from functools import partial

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_graphmarl.common.extractors import HGATExtractor

ENTITY_DIM = 7  # the MPE entity features: rel pos, vel, size, distance, inactive


def slot_groups(n_entities: int) -> list[int]:
    """The group of each slot: the agent, ``n_entities / 2 - 1`` teammates, ``n_entities / 2`` landmarks."""
    n_slots = n_entities // 2
    return [0] + [1] * (n_slots - 1) + [2] * n_slots


def navigation_batch(
    batch_size: int, n_agents: int, n_entities: int, device: th.device
) -> dict[str, th.Tensor]:
    """Random entity graphs of ``n_agents`` agents and landmarks in the slots of :func:`slot_groups`."""
    n_slots = n_entities // 2
    real = [0, *range(1, n_agents), *range(n_slots, n_slots + n_agents)]
    entities = th.zeros(batch_size, n_entities, ENTITY_DIM, device=device)
    entities[:, real] = th.randn(batch_size, len(real), ENTITY_DIM, device=device)
    mask = th.zeros(batch_size, n_entities, device=device)
    mask[:, real] = 1
    group = th.tensor(slot_groups(n_entities), dtype=th.float32, device=device).expand(batch_size, -1)
    return {"entities": entities, "entity_mask": mask, "entity_group": group.contiguous()}


def graph_space(n_entities: int, layout: str) -> spaces.Dict:
    """The observation space; ``layout="fixed"`` fixes each slot's group by its bounds, ``"any"`` does not."""
    if layout == "fixed":
        groups = np.array(slot_groups(n_entities), dtype=np.int64)
        group_space = spaces.Box(groups, groups, dtype=np.int64)
    else:
        group_space = spaces.Box(0, 4, (n_entities,), np.int64)
    return spaces.Dict(
        {
            "entities": spaces.Box(-np.inf, np.inf, (n_entities, ENTITY_DIM), np.float32),
            "entity_mask": spaces.Box(0, 1, (n_entities,), np.int8),
            "entity_group": group_space,
        }
    )


#: (layout, groups, input checks) of the timed extractors; the groups are read off the space when None.
VARIANTS = (
    ("any", None, True),
    ("any", None, False),
    ("any", ("self", "teammates", "landmarks"), True),
    ("fixed", None, True),
)


def forward(extractor: HGATExtractor, batch: dict[str, th.Tensor]) -> None:
    with th.no_grad():
        extractor(batch)


def forward_backward(extractor: HGATExtractor, batch: dict[str, th.Tensor]) -> None:
    extractor.zero_grad(set_to_none=True)
    extractor(batch).square().mean().backward()


def time_calls(fns: list, repeats: int, warmup: int, device: th.device) -> list[float]:
    """Median wall time of each ``fn()`` in milliseconds, the calls taken in turn (one of each per repeat)
    so that every function meets the same load on a busy machine."""
    for fn in fns:
        for _ in range(warmup):
            fn()
    times: list[list[float]] = [[] for _ in fns]
    for _ in range(repeats):
        for fn, fn_times in zip(fns, times):
            if device.type == "cuda":
                th.cuda.synchronize(device)
            start = time.perf_counter()
            fn()
            if device.type == "cuda":
                th.cuda.synchronize(device)
            fn_times.append(1e3 * (time.perf_counter() - start))
    return [statistics.median(fn_times) for fn_times in times]


def bench(args: argparse.Namespace) -> list[dict]:
    device = th.device(args.device)
    th.manual_seed(0)
    rows = []
    for n_agents in args.n_agents:
        for n_entities in sorted({2 * n_agents, 2 * args.n_max}):
            batch = navigation_batch(args.batch_size, n_agents, n_entities, device)
            extractors = [
                HGATExtractor(
                    graph_space(n_entities, layout),
                    hidden_dim=args.hidden_dim,
                    n_heads=args.n_heads,
                    check_inputs=check_inputs,
                    groups=groups,
                ).to(device)
                for layout, groups, check_inputs in VARIANTS
            ]
            forward_ms = time_calls([partial(forward, e, batch) for e in extractors], args.repeats, args.warmup, device)
            backward_ms = time_calls(
                [partial(forward_backward, e, batch) for e in extractors], args.repeats, args.warmup, device
            )
            for (layout, _, check_inputs), extractor, fwd, fwd_bwd in zip(
                VARIANTS, extractors, forward_ms, backward_ms
            ):
                rows.append(
                    {
                        "n_agents": n_agents,
                        "n_entities": n_entities,
                        "layout": layout,
                        "groups": len(extractor.hgat.groups),
                        "check_inputs": check_inputs,
                        "forward_ms": fwd,
                        "forward_backward_ms": fwd_bwd,
                    }
                )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="few repeats; N = 3 and 15 unless --n-agents")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch-size", type=int, default=1024)
    parser.add_argument("--n-agents", type=int, nargs="+", default=None, help="team sizes (3 5 10 15)")
    parser.add_argument("--n-max", type=int, default=15, help="team size the padded layout serves")
    parser.add_argument("--hidden-dim", type=int, default=128)
    parser.add_argument("--n-heads", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=None, help="torch CPU threads")
    parser.add_argument("--json", default=None, help="also write the results to this file")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.warmup = 3, 1
    if args.n_agents is None:
        args.n_agents = [3, 15] if args.quick else [3, 5, 10, 15]
    if max(args.n_agents) > args.n_max:
        parser.error(f"--n-agents {max(args.n_agents)} exceeds --n-max {args.n_max}, the padding bound")
    if args.threads is not None:
        th.set_num_threads(args.threads)

    rows = bench(args)
    print(
        f"HGATExtractor, batch {args.batch_size}, d={args.hidden_dim}, heads={args.n_heads}, device {args.device}"
    )
    print(f"{'N':>3} {'E':>3} {'layout':>6} {'groups':>6} {'checks':>6} {'forward ms':>11} {'fwd+bwd ms':>11}")
    for row in rows:
        print(
            f"{row['n_agents']:>3} {row['n_entities']:>3} {row['layout']:>6} {row['groups']:>6} "
            f"{row['check_inputs']!s:>6} "
            f"{row['forward_ms']:>11.2f} {row['forward_backward_ms']:>11.2f}"
        )
    if args.json:
        with open(args.json, "w") as file:
            json.dump({"config": vars(args), "results": rows}, file, indent=2)


if __name__ == "__main__":
    main()

"""`rig check SEQUENCE [--config PATH]`: validate a sequence without running it.

Loads the sequence exactly as `rig run` does (syntax, keys, conditions, the limits of the
rig configuration, the rates the controllers follow), then lists the steps with their durations and the total: what an
operator reads before starting a test. A refusal is one line and exit status 2.
"""
from __future__ import annotations

from rig.sequence import load_sequence

def register(sub) -> None:
    p = sub.add_parser("check", help="validate a sequence against the rig limits, without running it")
    p.add_argument("sequence", metavar="SEQUENCE", help="sequence file (configs/sequences/*.yaml)")
    p.add_argument("--config", default=None, metavar="PATH",
                   help="rig configuration with the limits (default configs/rig.yaml)")
    p.add_argument("--gains", default=None, metavar="PATH",
                   help="controller gains (default configs/controllers.yaml)")
    p.add_argument("--params", default=None, metavar="PATH",
                   help="plant parameters (default configs/plant/empact.yaml)")
    p.set_defaults(func=run)


def run(args) -> int:
    from controllers.gains import load_gains
    from plant.params import load_params
    from rig.rigconfig import load_rig_config
    rc = load_rig_config(args.config)
    seq = load_sequence(args.sequence, rc.limits, load_params(args.params),
                        gains=load_gains(args.gains))
    for line in report(seq):
        print(line)
    print("OK")
    return 0


def report(seq) -> list[str]:
    """The step table and totals that `rig check` prints."""
    lines = [f"sequence '{seq.name}' ({seq.file}): {len(seq.steps)} steps"]
    if seq.description:
        lines.append("  " + " ".join(seq.description.split()))
    for rule in seq.aborts:
        lines.append(f"  abort when {rule.condition.text}: {rule.reason}")
    width = min(40, max((len(s.name) for s in seq.steps), default=4))
    for s, t in zip(seq.steps, seq.schedule):
        dur = f"<= {s.timeout:.2f} s" if s.kind == "wait" else f"{s.duration:.2f} s"
        lines.append(f"  {s.index + 1:>4}  t={t:8.2f}  {s.name:<{width}}  {dur:>10}  {s.describe()}")
    lines.append(total_line(seq))
    return lines


def total_line(seq) -> str:
    """The sequence's nominal total and worst case, as `rig check` and `rig run` say it."""
    return (f"total {seq.total:.2f} s nominal (waits end when their condition holds, shifts "
            f"take their expected time); at most {seq.longest:.2f} s if every wait and "
            "shift takes its timeout")

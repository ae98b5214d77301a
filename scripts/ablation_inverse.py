"""The inverse ablation on one scene: the paper profile plus one group of the default's departures.

``icf bench ablation`` takes one group at a time *away* from the default (which departures are
needed); this adds one group at a time *to* the paper profile (which departure alone suffices),
for ICF-PRM on one scenario and seed, lockstep. One JSON line per group on stdout:

    python scripts/ablation_inverse.py static2 0

Used for docs/results.md ("The paper's table on the paper-scale scenes").
"""

from __future__ import annotations

import argparse
import dataclasses
import json

from icf_jax.planners.profile import ABLATIONS, PROFILES
from icf_jax.planners.registry import make_planner
from icf_jax.sim.simulate import simulate
from icf_jax.world.scenarios import SCENARIOS, load_scenario
from icf_jax.world.scene import build_world


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", choices=sorted(SCENARIOS))
    parser.add_argument("seed", type=int, nargs="?", default=0)
    parser.add_argument("--method", default="icf-prm", choices=("icf-prm", "icf-rrtstar"))
    args = parser.parse_args()
    default, paper = PROFILES["default"], PROFILES["paper"]
    scenario = load_scenario(args.scenario)
    for group, fields in ABLATIONS.items():
        name = "paper+" + group.removeprefix("no-")
        prof = dataclasses.replace(paper, name=name, **{f: getattr(default, f) for f in fields})
        world = build_world(scenario)
        planner = make_planner(args.method, world, scenario, seed=args.seed, profile_name=prof)
        r = simulate(scenario, planner=planner, world=world).summary()
        line = dict(
            scenario=args.scenario, seed=args.seed, profile=name, success=r["success"],
            reason=r["reason"], path_length=round(r["path_length"], 2),
            duration=round(r["duration"], 1),
            final_position_error=round(r["final_position_error"], 3),
            closest_pair=r["closest_pair"],
        )  # fmt: skip
        print(json.dumps(line), flush=True)


if __name__ == "__main__":
    main()

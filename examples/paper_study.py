"""The paper's study from Python (docs/api.md): scan, continuation, multistart, one file.

    python examples/paper_study.py [CONFIG.toml [OUT.h5 [KEY=VALUE ...]]]

The overrides are those of ``eqscan run --set``; tests/test_api.py runs this script on a
coarse grid with a few starts.
"""

import sys

import eqscan

args = sys.argv[1:] + ["configs/paper.toml", "out/paper_api.h5"][len(sys.argv[1:]):]
config = eqscan.load_config(args[0], args[2:])
model = eqscan.load_model(config)                      # tables + C¹ fit + aircraft
seeds = eqscan.scan_equilibria(model)                  # zero-gravity equilibria (Fig. 1)
print("zero gravity:", seeds.labels, seeds.table()["alpha_deg"].round(2))
branches = eqscan.continue_branches(model, seeds)      # C_W up to the complete model (Fig. 2)
print("branches:", branches.labels)
found = eqscan.multistart_equilibria(model, branches=branches)   # the completeness check
print("multistart:", found.n_equilibria, "equilibria at T =", round(found.thrust_N), "N")
eqscan.save_results(args[1], model, seeds, branches, found, overwrite=True)
print("wrote", args[1], eqscan.read_result(args[1]).groups()[:3])

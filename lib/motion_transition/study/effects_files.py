"""Where the sweeps' judged comparisons are committed: the effects files notebooks 04, 05, 07,
08 and 09 write, per sweep, read by the README's claims list (``sweep_claims.readme_claims``) and by
its headline's ablation sentence (``front_door``). A module of its own, with no imports, so that
the front door (which the reports index imports) does not import the sweeps."""

# (sweep, the gathering notebook's data folder, its effects files); a sweep's first file is its
# comparison against the method at the sweep's size.
EFFECT_SOURCES = (("z_target", "04_ablation_z_target_data", ("effects.csv",)),
                  ("z_dt", "05_ablation_z_dt_data", ("effects.csv",)),
                  ("lstm_size", "07_size_sweep_data", ("effects_against_lstm512.csv", "effects_against_paper.csv")),
                  ("paper_tables", "08_paper_tables_data", ("effects.csv",)),
                  ("planted_feet", "09_planted_feet_data", ("effects.csv",)))
# The study's own ablations (the paper has none), apart from the paper's claims of 08.
ABLATION_SWEEPS = ("z_target", "z_dt", "lstm_size")

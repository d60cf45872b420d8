"""One-off studies kept for the record (sweeps, mechanism checks), outside the installed packages.

Run each from the repository root as ``python -m studies.<name>``; each writes its
outputs under ``results/`` and prints what it measured. Studies tune only on validation
seeds (``envs.seeds.VALIDATION_SEEDS``); they may *report* on evaluation seeds.

| module                 | what it does                                                          |
|------------------------|-----------------------------------------------------------------------|
| `studies.dme_sweep`    | gain × μ of the DME law: CSV, heatmap, the shipped `dme`/`dme-hold` setting |
| `studies.dme_alignment`| where DME helps: ratio vs initial deviation; pinv from pre-aligned starts |
| `studies.tune_gains`   | grid search of the `dme-gradient` and `rns` gains                     |
"""

"""Analysis of SALAS experiments: tables, statistics and the paper's figures.

load (an experiment folder as tidy tables), stats (curves, belts, t_beta, CIs, IQM), plots (the
figures), report (report.md + figures: `salas report` and the pipeline's report stage), hyperparams
(the report's section on `salas tune`), salas_results.ipynb (the notebook). It reads folders laid
out as salas_ray.layout says and sits below the pipeline, which calls it (README "Layout").
"""

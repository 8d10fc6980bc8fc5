"""Analysis of SALAS experiments: tables, statistics and the paper's figures.

load (an experiment folder as tidy tables), stats (curves, belts, t_beta, CIs, IQM), plots (the
figures), report (report.md + figures: `salas report` and the pipeline's report stage),
synthetic (a fake experiment folder for tests), salas_results.ipynb (the notebook).
"""

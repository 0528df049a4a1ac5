"""The paper's Section 5 experiments: random structure sets drawn from known families, the run
harness (single and multiple iterations, with and without CCS), scores and statistics, the
Markdown report beside the published figures, PNG plots, and the ``artgrid experiment`` command.
"""

"""Monte Carlo of the navigation filter over the paper's two scenarios (`horizon-nav
filter-mc`): `config` (the set-up), `run_one` (one run in a worker), `summary` (NEES / NIS
and errors), `report` (figures like the paper's Figs. 15-16)."""

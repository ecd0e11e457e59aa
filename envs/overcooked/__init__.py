"""Overcooked-AI for rpt (``pip install 'rpt[overcooked]'``): the game with its 2019 cooking rule
(:mod:`envs.overcooked.game`) and the 2019 human games that behaviour-cloned human proxies learn from
(:mod:`envs.overcooked.human_data`)."""

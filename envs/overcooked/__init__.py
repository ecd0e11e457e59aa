"""Overcooked-AI for rpt (``pip install --no-deps overcooked-ai==1.1.0``; ``make install`` does): the game with its
2019 cooking rule (:mod:`envs.overcooked.game`) and the 2019 human games that behaviour-cloned human proxies learn
from (:mod:`envs.overcooked.human_data`)."""

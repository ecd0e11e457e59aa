"""Roles, the team and its opponents, read from slot names alone (no torch, no env): what ``rpt show`` and the
report say of a game's sides.

A slot's role is its name without the trailing index (``adversary_1`` -> ``adversary``). By default every agent
is on the team, and the team return sums every agent's reward: right for a cooperative game such as HeMAC. In a
mixed-motive game (mpe2's simple_crypto: ``alice`` and ``bob`` against ``eve``) that sum adds the opponents'
reward to the team's; ``rpt train --team alice --team bob`` names the roles that form the team, so that the team
return sums only theirs, the others' reward is reported apart (``opponent_return``), and ZSC and cross-play put a
partner only in the team's slots. A run trained without ``--team`` on a game whose roles' returns move against
each other is named by :func:`opposed_roles`, so that the summed return is never taken silently for a team's.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass

from rpt_cli.errors import RptError, did_you_mean


def slot_role(slot: str) -> str:
    """The role of a slot: its name without the trailing index ('drone_1' -> 'drone')."""
    head, _, tail = slot.rpartition("_")
    return head if head and tail.isdigit() else slot


def roles_of(slots: Sequence[str]) -> list[str]:
    """The roles of ``slots``, sorted."""
    return sorted({slot_role(s) for s in slots})


def role_plural(role: str) -> str:
    """The English plural of a role name, as ``--slots`` takes and messages print it: drone -> drones, adversary
    -> adversaries, boss -> bosses, box -> boxes, coach -> coaches, hero -> heroes (a vowel before the y or the o
    keeps it plain: key -> keys, radio -> radios)."""
    if role.endswith("y") and len(role) > 1 and role[-2] not in "aeiou":
        return role[:-1] + "ies"
    if role.endswith(("s", "x", "z", "ch", "sh")) or (role.endswith("o") and len(role) > 1 and role[-2] not in "aeiou"):
        return role + "es"
    return role + "s"


def role_of_plural(word: str, roles: Sequence[str]) -> str | None:
    """The role ``word`` names in the plural: its English plural (:func:`role_plural`), the naive one (role +
    "s", which rpt once printed) or role + "es" (piano -> pianos and hero -> heroes both pass); None if it names
    none."""
    for role in roles:
        if word in (role_plural(role), f"{role}s", f"{role}es"):
            return role
    return None


def slot_choices(slots: Sequence[str], team_roles: Sequence[str] = ()) -> list[str]:
    """What ``--slots`` may name: ``all``, or the slots of one role in the English plural (``drones``,
    ``adversaries``: :func:`role_plural`); where ``--team`` named the team, only its roles."""
    return ["all", *(role_plural(r) for r in roles_of(slots) if not team_roles or r in team_roles)]


def check_team_roles(team: Sequence[str], slots: Sequence[str]) -> tuple[str, ...]:
    """The roles ``--team`` names (a role, or its plural; a comma-separated list counts as several), checked
    against the game's ``slots``, in the game's order of roles. Refused in one line: an unknown role, and a team
    of every role (leave ``--team`` out: every agent is then on the team). ``()`` stays ``()``."""
    roles = roles_of(slots)
    named: list[str] = []
    for word in (w.strip() for item in team for w in str(item).split(",")):
        if not word:
            continue
        role = word if word in roles else role_of_plural(word, roles)
        if role is None:
            raise RptError(
                f"unknown --team role '{word}'; {did_you_mean(word, roles)}the game's roles: {', '.join(roles)}"
            )
        if role not in named:
            named.append(role)
    if named and len(named) == len(roles):
        every = ", ".join(roles)
        raise RptError(f"--team names every role of the game ({every}); leave it out: every agent is then on the team")
    return tuple(r for r in roles if r in named)


def team_slots(slots: Sequence[str], team: Sequence[str]) -> list[int]:
    """The indices of the team's slots: those of the ``team`` roles, or every slot when ``team`` is empty."""
    if not team:
        return list(range(len(slots)))
    return [k for k, s in enumerate(slots) if slot_role(s) in team]


def opponent_slots(slots: Sequence[str], team: Sequence[str]) -> list[int]:
    """The indices of the slots outside the team (none when ``team`` is empty)."""
    inside = set(team_slots(slots, team))
    return [k for k in range(len(slots)) if k not in inside]


def sides_text(slots: Sequence[str], team: Sequence[str]) -> str:
    """``"alice, bob (opponents: eve, reported apart as opponent_return)"``, or ``"every agent"``."""
    if not team:
        return "every agent"
    others = [r for r in roles_of(slots) if r not in team]
    return f"{', '.join(team)} (opponents: {', '.join(others)}, reported apart as opponent_return)"


@dataclass(frozen=True)
class Opposition:
    """Two roles whose episode returns move against each other."""

    first: str
    second: str
    r: float
    """Pearson correlation of the two roles' episode returns."""
    episodes: int
    p: float
    """One-sided p-value of ``r < 0`` (Fisher's z)."""

    def text(self) -> str:
        # A p-value below the normal tail's floating-point reach is said as a bound, never "p = 0".
        p = f"p = {self.p:.1g}" if self.p >= 1e-15 else "p < 1e-15"
        return f"{self.first} and {self.second} (r = {self.r:.2f} over {self.episodes} episodes, {p})"


#: The fewest episodes :func:`opposed_roles` judges from, and the one-sided level at which it names a pair.
MIN_EPISODES = 20
OPPOSITION_LEVEL = 0.01


def opposed_roles(slots: Sequence[str], returns: Sequence[Sequence[float]]) -> list[Opposition]:
    """The pairs of roles whose returns (a role's: the sum of its slots' returns in an episode; ``returns``: one row
    of slot returns per episode) are negatively correlated at the one-sided level :data:`OPPOSITION_LEVEL`, from
    :data:`MIN_EPISODES` episodes on. In a cooperative game the roles' returns rise and fall together; in a
    mixed-motive one what one side gains the other loses, and summing them mixes the sides. A role whose return
    never varies is left out."""
    roles = roles_of(slots)
    if len(roles) < 2 or len(returns) < MIN_EPISODES:
        return []
    index = [slot_role(s) for s in slots]
    series = {r: [sum(x for x, who in zip(row, index, strict=True) if who == r) for row in returns] for r in roles}
    found = []
    for i, a in enumerate(roles):
        for b in roles[i + 1 :]:
            if statistics.pstdev(series[a]) == 0 or statistics.pstdev(series[b]) == 0:
                continue
            r = statistics.correlation(series[a], series[b])
            if r >= 0:
                continue
            n = len(returns)
            z = math.atanh(max(r, -0.999999)) * math.sqrt(n - 3)
            p = statistics.NormalDist().cdf(z)
            if p < OPPOSITION_LEVEL:
                found.append(Opposition(a, b, r, n, p))
    return found


def mixed_motive_note(pairs: Sequence[Opposition]) -> str:
    """What ``rpt show`` and the report say of a run without ``--team`` whose roles' returns are opposed."""
    return (
        f"every agent (the team return sums all their rewards), but the returns of "
        f"{'; '.join(p.text() for p in pairs)} move against each other: if these roles are opponents, train with "
        "--team ROLE for the team's roles (their return is then the team return, the others' is reported apart)"
    )

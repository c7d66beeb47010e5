"""The roll call (docs/market.md, section 8): with every member's claim of the view in, the
caller takes into trust the contracts that the members hold fewer of than their POIs still
need. Only the world's signed notice of a loss (a view change) takes a member's claim out;
no timeout does."""
from __future__ import annotations

from collections import Counter


def orphans(claims: dict, members, own: tuple, remaining, adopt, contract_pois) -> dict:
    """Contract -> POI for the contracts nobody among ``members`` holds that their POIs
    still need (lowest ids first: which token is re-issued does not matter); of the POIs
    ``adopt`` only, when given. ``claims``: member -> its :class:`Claim`; ``own``: what the
    caller answers for."""
    held = set(own)
    for claim in claims.values():
        if claim.uav in members:
            held.update(claim.contracts)
    count = Counter(contract_pois[c] for c in held)
    contracts_of: dict[int, list[int]] = {}
    for contract, poi in enumerate(contract_pois):
        contracts_of.setdefault(poi, []).append(contract)
    found = {}
    for poi, need in enumerate(remaining):
        if adopt is not None and poi not in adopt:
            continue
        free = [c for c in contracts_of.get(poi, ()) if c not in held]
        found.update({c: poi for c in free[:max(need - count[poi], 0)]})
    return found


def adopt_orphans(s, holdings, contract_pois, events: list) -> None:
    """The caller, with every member's claim of the view in (``s``: its session), takes
    the orphans into its trust, to auction them first."""
    found = orphans(s.claims, s.members, holdings.answers_for(), s.remaining, s.adopt,
                    contract_pois)
    if found:
        holdings.adopt(found)
        events.append(('info', f'auctioning contracts {sorted(found)} that no live UAV holds'))
    holdings.claim(s.id, s.view)        # what the roll call went by, its adoptions too

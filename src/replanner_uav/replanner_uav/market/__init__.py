"""The contract market (docs/market.md): one module per section of its specification.

- :mod:`.agent`: what a UAV does with each message and the clock; views (section 1),
  retries (section 9);
- :mod:`.phases` and :mod:`.rounds`: a round's phases, the matching, stages (4, 10);
- :mod:`.intake`: which of a round's messages it keeps (4);
- :mod:`.seller`, :mod:`.bidder`: what a member offers and bids (5, 6);
- :mod:`.handshake`, :mod:`.purchases`: award, acknowledgement and confirmation (7);
- :mod:`.roll`: the roll call (8);
- :mod:`.journal`: what a member sends again (9);
- :mod:`.holdings`: contracts, trust, escrow, capital and the tour, kept in step (3);
- :mod:`.checks`: what a member drops, and why (2 to 8);
- :mod:`.ledger`, :mod:`.trades`, :mod:`.conduct`, :mod:`.acceptances`: the public ledger,
  and the breaches it shows; :mod:`.digests`: where two members' decisions part (13);
- :mod:`.deal`, :mod:`.bus`: the initial deal; an in-process bus without faults.
"""
from .agent import Bus, MarketAgent
from .bus import LocalBus, run_session
from .deal import initial_deal
from .holdings import Holdings, Valuer
from .rounds import Phase, match

MARKET_RULES = 20
"""Version of the trading rules (bumped when a change alters outcomes; caches key on it)."""

__all__ = ['Bus', 'Holdings', 'LocalBus', 'MARKET_RULES', 'MarketAgent', 'Phase', 'Valuer',
           'initial_deal', 'match', 'run_session']

"""A UAV's tour over the POIs of the contracts it holds, and what a contract is worth to it.

Costs come from the UAV's own table (:func:`replanner_uav.qtable.greedy_legs`). The utility
of a tour is what the reward function would pay for flying it: each visit's time-falling
POI reward minus the cost of the steps and distance flown to make it, with the market's
own price of a POI's wait if that is higher than the reward's time decay. A tour is flown
in its order: the visits after a leg the table cannot fly, or past the step limit, earn
nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from replanner_world.reward import RewardConfig

from .qtable import Legs


@dataclass
class CostModel:
    """Leg costs as one UAV's table sees them, from where it is now."""

    lead: Legs
    """From the UAV's current cell to each POI: (pois,) steps and distance."""
    legs: Legs
    """From each POI to each POI: (pois, pois)."""
    now: int
    horizon: int
    reward: RewardConfig
    latency_price: float = 0.0
    """See :attr:`replanner_uav.config.MarketConfig.latency_price`."""

    def __post_init__(self):
        # Plain lists: the utility loop below runs thousands of times per market session.
        self._lead = (self.lead.steps.tolist(), self.lead.distance.tolist())
        self._legs = (self.legs.steps.tolist(), self.legs.distance.tolist())

    def reachable(self, poi: int, via=()) -> bool:
        """The table flies to ``poi`` in time from here, or at all from a POI of ``via``
        that it reaches that way itself (a chain of legs that starts here: two POIs the
        table only flies between do not vouch for each other)."""
        if self._in_time(poi):
            return True
        steps = self._legs[0]
        frontier = [q for q in via if q != poi and self._in_time(q)]
        seen = set(frontier)
        while frontier:
            q = frontier.pop()
            if steps[q][poi] < math.inf:
                return True
            more = [r for r in via if r != poi and r not in seen and steps[q][r] < math.inf]
            seen.update(more)
            frontier += more
        return False

    def _in_time(self, poi: int) -> bool:
        return self.now + self._lead[0][poi] <= self.horizon

    def leg(self, prev: int | None, poi: int) -> tuple[float, float]:
        if prev is None:
            return self._lead[0][poi], self._lead[1][poi]
        return self._legs[0][prev][poi], self._legs[1][prev][poi]


def utility(model: CostModel, order) -> float:
    """Reward the tour would earn minus the cost of flying it, as far as the limit allows."""
    return evaluate(model, order)[0]


def evaluate(model: CostModel, order) -> tuple[float, float, int]:
    """The tour's utility, the step of its last visit (``now`` for an empty tour) and how
    many of its visits it makes (it stops at a leg the table cannot fly, or at the step
    limit)."""
    reward = model.reward
    # RewardConfig.poi_value(t) written out (t never passes the horizon here): this loop
    # runs for every insertion the market tries, and numpy scalars would slow it tenfold.
    full = reward.poi_reward
    decay = max(reward.poi_reward * reward.time_decay / model.horizon, model.latency_price)
    value = 0.0
    t = float(model.now)
    prev = None
    made = 0
    for poi in order:
        steps, distance = model.leg(prev, poi)
        if t + steps > model.horizon:    # also a leg the table cannot fly: the UAV flies
            break                        # its tour in order, and would hover there
        t += steps
        value += full - decay * t - reward.step_cost * steps - reward.move_cost * distance
        prev = poi
        made += 1
    return value, t, made


def finish_of(model: CostModel, order) -> float:
    _, finish, made = evaluate(model, order)
    return finish if made == len(order) else float(model.horizon)


def shortness(model: CostModel, order) -> tuple[int, float, float]:
    """What the shortest order minimizes: the visits missed first, then the step of the
    last visit, then the utility given up."""
    value, finish, made = evaluate(model, order)
    return -made, finish, -value


class Tour:
    """An ordered list of POIs with cheapest insertion, removal and relocation."""

    def __init__(self, model: CostModel, order=()):
        self.model = model
        self.order: list[int] = list(order)

    def value(self) -> float:
        return utility(self.model, self.order)

    def score(self) -> tuple[int, float]:
        """The visits the tour makes, then its utility: what its order is chosen by."""
        value, _, made = evaluate(self.model, self.order)
        return made, value

    def finish(self) -> float:
        """The step of the tour's last visit; the horizon if it does not make them all (a
        UAV that would hover short of a POI it holds never finishes)."""
        return finish_of(self.model, self.order)

    def finish_without(self, poi: int) -> float:
        return finish_of(self.model, [p for p in self.order if p != poi])

    def insertion(self, poi: int, bonus=None) -> tuple[float, int]:
        """Best gain of inserting ``poi`` and where: the position that makes the most visits,
        then the highest gain (the latest position on ties, so that a POI the table cannot
        reach goes to the end instead of blocking the tour). A UAV flies what it holds, so
        no order may buy utility by never arriving (late visits can be worth less than
        nothing to it). ``bonus(finish)`` adds to the gain what the new finish step is
        worth, if the tour still makes every visit (a bonus must not pay for a POI the UAV
        would never reach)."""
        base = self.value()
        best, best_at = (-1, -math.inf), len(self.order)
        for at in range(len(self.order), -1, -1):
            value, finish, made = evaluate(self.model,
                                           self.order[:at] + [poi] + self.order[at:])
            complete = made == len(self.order) + 1
            gain = value - base + (bonus(finish) if bonus and complete else 0.0)
            if (made, gain) > (best[0], best[1] + 1e-9):
                best, best_at = (made, gain), at
        return best[1], best_at

    def removal_loss(self, poi: int) -> float:
        """What the tour loses without ``poi`` (negative: the POI is a burden)."""
        return self.value() - utility(self.model, [p for p in self.order if p != poi])

    def exchanged(self, out: int, poi: int) -> 'Tour':
        """This tour with ``out`` handed over and ``poi`` put where the tour ends soonest
        (then at the best utility)."""
        rest = [p for p in self.order if p != out]
        orders = [rest[:at] + [poi] + rest[at:] for at in range(len(rest) + 1)]
        return Tour(self.model, min(orders, key=lambda order: shortness(self.model, order)))

    def insert(self, poi: int) -> None:
        _, at = self.insertion(poi)
        self.order.insert(at, poi)

    def remove(self, poi: int) -> None:
        self.order.remove(poi)

    def improve(self, max_passes: int = 10) -> None:
        """Relocate single POIs while that raises the score (or-opt with segments of 1)."""
        for _ in range(max_passes):
            improved = False
            for poi in list(self.order):
                before = self.score()
                self.order.remove(poi)
                gain, at = self.insertion(poi)
                self.order.insert(at, poi)
                if self.score() > (before[0], before[1] + 1e-9):
                    improved = True
            if not improved:
                return

    def shorten(self, longest_segment: int = 3) -> None:
        """Reorder the tour to finish soonest, keeping every visit it makes (or-opt: move
        runs of up to ``longest_segment`` POIs, either way round, while that helps; ties
        keep the higher utility). The market values contracts by the reward, which favours
        early visits; the mission ends with the last one."""
        best = shortness(self.model, self.order)
        improved = True
        while improved:
            improved = False
            for length in range(1, longest_segment + 1):
                for start in range(len(self.order) - length + 1):
                    run = self.order[start:start + length]
                    rest = self.order[:start] + self.order[start + length:]
                    for at in range(len(rest) + 1):
                        for piece in (run, run[::-1]):
                            order = rest[:at] + piece + rest[at:]
                            score = shortness(self.model, order)
                            if score < best:
                                self.order, best, improved = order, score, True

    def next_target(self) -> int | None:
        return self.order[0] if self.order else None


MEMO_LIMIT = 100_000
"""Answers a valuer keeps (then starts again): a session needs far fewer."""


class TourValuer:
    """The market's view of a UAV (see :class:`replanner_uav.market.Valuer`): what a contract's
    POI is worth to its tour, and the tour kept in step with what the wallet holds.

    With a ``finish_price`` a bid also prices the mission's time: the seller announces
    when it would finish with and without the contract, and the bidder adds what the pair's
    later finish step gains by the move, ``finish_price`` per step (see
    :attr:`replanner_uav.config.MarketConfig.makespan_price`).
    """

    def __init__(self, tour: Tour, can_serve=None, needs_route: bool = True):
        self.tour = tour
        self._can_serve = can_serve
        self.needs_route = needs_route
        """Serving a POI needs a route of the table to it (False while the tables learn,
        when a UAV keeps what it cannot reach yet: that is what it must learn)."""
        self._bid_at: dict[tuple, int] = {}
        """Where each bid of the round would put its POI, by (POI, the seller's quote)."""
        self._known: dict[tuple, object] = {}
        self._known_for = None
        """What :meth:`_memo` computed, for the cost model it was computed on."""
        self.shortest = False
        """The tour is kept in its shortest order (while a session rebalances)."""

    def reservation(self, poi: int) -> float:
        return self.tour.removal_loss(poi)

    def quote(self, poi: int) -> tuple[float, float]:
        """The seller's finish step with and without ``poi``, announced with its auction
        (without it, in the shortest order of the rest while the session rebalances)."""
        if not self.shortest:
            return self.tour.finish(), self.tour.finish_without(poi)

        def shortest_rest():
            rest = Tour(self.tour.model, [p for p in self.tour.order if p != poi])
            rest.shorten()
            return self.tour.finish(), rest.finish()
        return self._memo(('quote', poi), shortest_rest)

    def marginal(self, poi: int, quote: tuple[float, float] | None = None,
                 finish_price: float = 0.0) -> float:
        bonus = None
        if quote is not None and finish_price > 0:
            seller_with, seller_without = quote
            before = max(seller_with, self.tour.finish())

            def bonus(finish):
                return finish_price * (before - max(seller_without, finish))
        gain, at = self._memo(('insertion', poi, quote, finish_price),
                              lambda: self.tour.insertion(poi, bonus))
        self._bid_at[(poi, quote)] = at
        return gain

    def swap_offer(self, poi: int, quote: tuple[float, float], own) -> tuple | None:
        """The POI of ``own`` (this UAV's own, that it may hand over) to give for ``poi`` so
        that this UAV ends soonest, with what the exchange is worth to it and the steps its
        tour ends at now and after: (POI, value, finish, finish after); None if no
        exchange brings the pair's later finish (seller's, from ``quote``, or this UAV's)
        forward."""
        return self._memo(('swap', poi, quote, tuple(own)),
                          lambda: self._best_swap(poi, quote, own))

    def _best_swap(self, poi: int, quote: tuple[float, float], own) -> tuple | None:
        now, held = self.tour.finish(), self.tour.value()
        before = max(quote[0], now)
        best = None
        for out in own:
            if out == poi:
                continue
            tour = self.tour.exchanged(out, poi)
            after, value = tour.finish(), tour.value()
            if after < before and (best is None or (after, -value) < best[0]):
                best = ((after, -value), out, value - held)
        return None if best is None else (best[1], best[2], now, best[0][0])

    def swap_value(self, out: int, poi: int) -> tuple[float, float]:
        """What handing over ``out`` for ``poi`` changes this UAV's utility by, and the step
        its tour would end at."""
        tour = self.tour.exchanged(out, poi)
        return tour.value() - self.tour.value(), tour.finish()

    def can_serve(self, poi: int) -> bool:
        """The POI still needs this UAV, and its table can fly there (in time from here, or
        from a POI of its tour)."""
        return (self._can_serve is None or self._can_serve(poi)) \
            and (not self.needs_route or self.tour.model.reachable(poi, self.tour.order))

    def gain(self, poi: int, quote: tuple[float, float] | None = None,
             bid: bool = False) -> None:
        """Insert ``poi`` where this UAV bid for it (``bid``: at the seller's ``quote``), or
        at its best place."""
        at = self._bid_at.get((poi, quote)) if bid else None
        if at is not None and at <= len(self.tour.order):
            self.tour.order.insert(at, poi)
        else:
            self.tour.insert(poi)
        self._changed()

    def give(self, poi: int) -> None:
        self.tour.remove(poi)
        self._changed()

    def rebalance(self) -> None:
        """The session's rebalancing stage begins: finish steps are what bids price now,
        so they are taken from the tour flown in its shortest order."""
        self.shortest = True
        self.tour.shorten()

    def settle(self) -> None:
        """The session is over: the UAV flies its tour as it stands (in its shortest order
        if the session rebalanced); the next session's trading values it by utility."""
        self.shortest = False

    def _memo(self, question: tuple, answer):
        """``answer()``, computed once per question and tour: in a session's rounds a bidder
        whose tour did not change meets the same lots again (a member that did not trade
        offers them again), and the answers depend on nothing else."""
        if self._known_for is not self.tour.model or len(self._known) > MEMO_LIMIT:
            self._known, self._known_for = {}, self.tour.model
        key = (tuple(self.tour.order), self.shortest, *question)
        if key not in self._known:
            self._known[key] = answer()
        return self._known[key]

    def _changed(self) -> None:
        """The tour changed: the places the bids found are stale."""
        self._bid_at.clear()
        if self.shortest:
            self.tour.shorten()

"""The step controller (h3d_fenicsx.stepping) on a scripted problem: cut-back and growth,
atomic steps, the event loop and the re-equilibration by continuation."""

from __future__ import annotations

import pytest

from h3d_fenicsx.stepping import Attempt, StepController, StepFailure


class Scripted:
    """A one-number problem: the state is the load reached; it records every call.

    ``fails(t, dt)`` says whether an increment fails; ``events_at`` is a set of loads
    at which one event is flagged once the increment reaching it converges. Each
    committed event leaves an out-of-balance of 1; a re-equilibration that removes more
    than ``rest_max`` of it at once fails (Newton cannot jump that far).
    """

    def __init__(self, fails=lambda t, dt: False, events_at=(), rest_max=1.0,
                 rest_always_fails=False, renew_at=(), renewal_flags=False):
        self.t = 0.0
        self.pending = 0
        self.committed_events = 0
        self.imbalance = 0.0
        self.fails, self.events_at, self.rest_max = fails, set(events_at), rest_max
        self.rest_always_fails = rest_always_fails
        self.renew_at, self.renewal_flags = set(renew_at), renewal_flags
        self.calls = []
        self.done = []

    def snapshot(self):
        return self.t, self.pending, self.committed_events, self.imbalance

    def restore(self, snap):
        self.calls.append(("restore", snap[0]))
        self.t, self.pending, self.committed_events, self.imbalance = snap

    def solve_increment(self, t, dt):
        self.calls.append(("increment", t, dt))
        assert t == self.t  # always from the committed state
        if self.fails(t, dt):
            return Attempt(False, iterations=7, why="scripted failure")
        self.t = t + dt
        if round(self.t, 12) in self.events_at:
            self.pending = 1
        return Attempt(True, iterations=2, evaluations=3)

    def solve_rest(self, fraction):
        self.calls.append(("rest", fraction))
        if self.rest_always_fails or fraction * self.imbalance > self.rest_max + 1e-12:
            return Attempt(False, iterations=5, why="rest failure")
        self.imbalance *= 1.0 - fraction
        return Attempt(True, iterations=1, evaluations=1)

    def pending_events(self):
        return self.pending

    def commit_events(self):
        n, self.pending = self.pending, 0
        self.committed_events += n
        self.imbalance = 1.0
        return n

    def commit_renewal(self):
        """A renewal at the loads of ``renew_at``: an out-of-balance of 1 and, with
        ``renewal_flags``, one more event."""
        self.calls.append(("renew", self.t))
        if round(self.t, 12) not in self.renew_at:
            return 0
        self.imbalance = 1.0
        if self.renewal_flags:
            self.pending = 1
        return 1

    def step_done(self, t, dt):
        self.done.append((t, dt))


def test_cut_back_and_growth():
    prob = Scripted(fails=lambda t, dt: dt > 0.3)
    ctl = StepController(prob, dt=1.0, dt_min=0.01, dt_max=1.0, grow=2.0, easy_iterations=None)
    steps = ctl.run(0.0, 1.0)
    # 1 fails, 0.5 fails, 0.25 ok; grown to 0.5: fails, 0.25 ok (twice); the last one is
    # cut to what remains, 0.25, and passes at once.
    assert [s.dt for s in steps] == [0.25, 0.25, 0.25, 0.25]
    assert [s.attempts for s in steps] == [3, 2, 2, 1]
    assert ctl.n_failures == 4 and prob.t == 1.0
    assert [s.index for s in steps] == [1, 2, 3, 4] and steps[-1].t == 1.0
    # counts: iterations of the converged solve, totals of all attempts
    assert steps[0].iterations == 2 and steps[0].total_iterations == 7 + 7 + 2
    assert steps[0].evaluations == 3 and steps[0].cuts == 2


def test_growth_only_after_easy_first_attempts():
    prob = Scripted()
    ctl = StepController(prob, dt=0.1, dt_min=0.01, dt_max=0.4, grow=2.0, easy_iterations=1)
    assert [s.dt for s in ctl.run(0.0, 0.5)] == pytest.approx([0.1] * 5)  # 2 its: never easy
    ctl = StepController(Scripted(), dt=0.1, dt_min=0.01, dt_max=0.4, grow=2.0,
                         easy_iterations=2)
    dts = [s.dt for s in ctl.run(0.0, 1.0)]
    assert dts[:3] == [0.1, 0.2, 0.4] and max(dts) == 0.4 and abs(sum(dts) - 1.0) < 1e-12
    assert ctl.next_dt == pytest.approx(min(2 * dts[-1], 0.8))


def test_minimum_increment_raises_with_the_committed_state_kept():
    prob = Scripted(fails=lambda t, dt: t >= 0.5)
    ctl = StepController(prob, dt=0.25, dt_min=0.1)
    with pytest.raises(StepFailure, match="minimum increment") as err:
        ctl.run(0.0, 1.0)
    assert prob.t == 0.5 and err.value.t == 0.5 and err.value.why == "scripted failure"
    assert err.value.dt == pytest.approx(0.125)


def test_event_loop_commits_and_reequilibrates_in_committed_fractions():
    prob = Scripted(events_at={0.5}, rest_max=0.25)
    ctl = StepController(prob, dt=0.25, dt_min=0.01, easy_iterations=None, grow=1.0)
    steps = ctl.run(0.0, 1.0)
    assert [s.events for s in steps] == [0, 1, 0, 0] and steps[1].event_rounds == 1
    rests = [c[1] for c in prob.calls if c[0] == "rest"]
    # Pieces of the imbalance (1): 1 F, 1/2 F, 1/4 ok; 1/2 of the 3/4 left F, 1/4 ok;
    # 1/2 left: 1/2 F, 1/4 ok; 1/4 left: all of it ok (size grew back to 1/2).
    assert rests == pytest.approx([1.0, 0.5, 0.25, 0.5 / 0.75, 0.25 / 0.75, 1.0, 0.5, 1.0])
    assert steps[1].reequilibration_cuts == 4 and steps[1].attempts == 1
    assert prob.imbalance == 0.0
    assert prob.done == [(0.0, 0.25), (0.25, 0.25), (0.5, 0.25), (0.75, 0.25)]


def test_failed_event_loop_restores_the_whole_step_and_cuts_it():
    prob = Scripted(events_at={0.5}, rest_always_fails=True)
    ctl = StepController(prob, dt=0.5, dt_min=0.2, grow=1.0, min_rest_fraction=0.25)
    with pytest.raises(StepFailure, match="re-equilibration after events"):
        ctl.run(0.0, 1.0)
    # The step 0 -> 0.5 converged, its event loop failed: restored to 0, cut to 0.25,
    # which reaches 0.25 (no event), then 0.25 -> 0.5 fails the same way.
    restores = [c for c in prob.calls if c[0] == "restore"]
    assert restores[0] == ("restore", 0.0) and prob.t == 0.25
    assert prob.committed_events == 0  # the committed events went with the restore
    assert (0.0, 0.5) not in prob.done


def test_event_loop_rounds_are_bounded():
    class Endless(Scripted):
        def commit_events(self):
            self.committed_events += 1
            return 1  # and the event stays pending

    prob = Endless(events_at={0.5})
    ctl = StepController(prob, dt=0.5, dt_min=0.5, max_event_rounds=3)
    with pytest.raises(StepFailure, match="did not settle in 3 rounds"):
        ctl.run(0.0, 1.0)
    assert prob.t == 0.0 and prob.committed_events == 0  # the step was taken back


def test_reequilibration_stops_early_when_new_events_are_pending():
    class Chained(Scripted):
        def solve_rest(self, fraction):
            att = super().solve_rest(fraction)
            if att.converged and self.committed_events == 1 and fraction < 1.0:
                self.pending = 1  # a second event appears during the continuation
            return att

    prob = Chained(events_at={0.5}, rest_max=0.5)
    ctl = StepController(prob, dt=0.5, dt_min=0.1, grow=1.0)
    steps = ctl.run(0.0, 1.0)
    assert steps[0].events == 2 and steps[0].event_rounds == 2
    rests = [c[1] for c in prob.calls if c[0] == "rest"]
    # Round 1: 1 F, 1/2 ok and a new event: stop. Round 2 (imbalance 1 again): 1 F,
    # 1/2 ok, then the other half (fraction 1 of what remains) ok.
    assert rests == [1.0, 0.5, 1.0, 0.5, 1.0]


def test_renewal_comes_once_after_the_events_then_its_events():
    prob = Scripted(events_at={0.5}, renew_at={0.5}, renewal_flags=True)
    ctl = StepController(prob, dt=0.5, dt_min=0.5)
    steps = ctl.run(0.0, 1.0)
    kinds = [c[0] for c in prob.calls if c[0] != "increment"]
    # step 1: event, rest, renewal, rest, the renewal's event, rest; step 2: renewal (none)
    assert kinds == ["rest", "renew", "rest", "rest", "renew"]
    assert [s.renewed for s in steps] == [1, 0]
    assert steps[0].events == 2 and prob.committed_events == 2
    assert prob.imbalance == 0.0


def test_no_renewal_no_extra_solve():
    prob = Scripted(events_at={0.5})
    StepController(prob, dt=0.5, dt_min=0.5).run(0.0, 1.0)
    kinds = [c[0] for c in prob.calls if c[0] != "increment"]
    assert kinds == ["rest", "renew", "renew"]


def test_a_stop_in_the_event_loop_restores_the_step_and_its_failure_count():
    """StopNow from a poll in the event round of the second step, after one cut-back of
    that step: the problem is back at the first step's state, n_failures as then."""
    from h3d_fenicsx.stepping import StopNow

    p = Scripted(fails=lambda t, dt: dt > 0.15, events_at={0.2})
    c = StepController(p, dt=0.1, dt_min=0.01, grow=2.0, dt_max=0.4)
    polls = []

    def poll():
        polls.append(p.t)
        if p.t > 0.15:
            raise StopNow("SIGTERM")

    c.poll = poll
    with pytest.raises(StopNow) as stop:
        c.run(0.0, 1.0)
    assert stop.value.why == "SIGTERM"
    assert [round(s.t, 12) for s in c.history] == [0.1]  # the committed step
    assert ("increment", 0.1, 0.2) in p.calls  # the cut back attempt of step 2
    assert round(p.t, 12) == 0.1 and p.pending == 0 and p.committed_events == 0
    assert p.calls[-1] == ("restore", p.t)  # the current step was restored
    assert c.n_failures == 0  # the cut-back of the abandoned step is not counted
    assert polls and round(polls[-1], 12) == 0.2  # the poll came in the event round

"""``zenrl watch`` shows the run's learner and its actors (ids below 1024), a screenful at most, however
many sources a stranger publishes as, and counts what it refused."""
from __future__ import annotations

from zenrl.launch.watch import live_line
from zenrl.launch.watch_view import LINE_EVERY_S, REDRAW_EVERY_S, LiveView
from zenrl.protocol import Metrics

RUN = "watched"


def metrics(role: str, source_id: str, **values: float) -> Metrics:
    return Metrics(RUN, role, source_id, "host", 1, 0.0, {"env_steps": 1.0, **values})


def test_the_live_block_is_a_screenful_learner_first_and_strangers_are_counted_not_shown():
    view = LiveView(rows=24, render=live_line)
    strangers = [metrics("actor", str(i)) for i in range(3000)]  # 1024 of these ids are an actor's
    odd = [metrics("actor", s) for s in ("007", "-1", "1e3", "+5", "١")] + [metrics("learner", "1"),
                                                                           metrics("spy", "0")]
    admitted = [view.admit(m) for m in [*strangers, *odd, metrics("learner", "0", steps_per_s=5.0)]]
    assert sum(admitted) == 1024 + 1 and admitted[-1]
    screen = view.block(now=0.0)
    assert len(screen) == 24 and screen[0].startswith("learner 0@host")
    assert [line.split()[1].split("@")[0] for line in screen[1:22]] == [str(i) for i in range(21)]  # in id order
    assert screen[22] == "... and 1003 more actors (ids 21 to 1023), not shown"
    assert screen[23] == ("refused 1983 metrics messages from no source of this run (bad_actor_id 1981, "
                          "not_the_learners_id 1, unknown_role 1)")
    assert len(view.latest) == 1025  # the roster is bounded by the ids, not by what was sent
    narrow = LiveView(rows=24, render=live_line, columns=30)
    narrow.admit(metrics("learner", "0", **{f"loss_{i}": 1.0 for i in range(100)}))
    assert [len(line) for line in narrow.screen()] == [30]  # a long line cannot wrap past the last row


def test_the_output_is_bounded_in_time_too():
    view = LiveView(rows=24, render=live_line)
    actor = metrics("actor", "3")
    view.admit(actor)
    assert view.line(actor, now=0.0) and not view.line(actor, now=LINE_EVERY_S / 2)  # a pipe: one line per source
    assert view.line(actor, now=LINE_EVERY_S)
    assert view.block(now=0.0) and not view.block(now=REDRAW_EVERY_S / 2)  # a terminal: nothing changed
    view.admit(actor)
    assert not view.block(now=REDRAW_EVERY_S / 2) and view.block(now=REDRAW_EVERY_S)
    view.admit(metrics("actor", "2000"))
    assert view.refused_news(now=0.0) and view.refused_news(now=1.0) is None  # told once, until it grows
    view.admit(metrics("actor", "2001"))
    assert view.refused_news(now=5.0) is None and "refused 2" in view.refused_news(now=20.0)

"""A signal from outside the package (tests/test_signals.py, tests/robot/test_play.py): the
squared prediction error of the last try, registered as "surprise"."""

from jaxcur import rls, signals


def surprise(config):
    return signals.observed(
        value=lambda t: (t.y - rls.margin(t.before, t.x)) ** 2, first=lambda context: 1.0
    )


signals.register("surprise", surprise, kind="observed", cite="squared error (a test plug-in)")

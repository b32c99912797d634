"""The errors a run can stop on, as one family the command line catches.

:class:`SimulationError` is what the simulation layer raises when a run cannot go on: the
engine's fault (:class:`hopperhet.engine.engine.EngineError`) and the clogged hopper
(:class:`hopperhet.simulation.ClogError`).  Each says how the command line reports it: a
``headline`` ("Error", "Clogged"), a ``details`` text after the message and an ``exit_code``;
the run file keeps every snapshot written before the stop.
"""


class SimulationError(RuntimeError):
    """A run stopped: its message, with the report and exit status the command line uses."""

    headline = "Error"
    exit_code = 1

    @property
    def details(self) -> str:
        """Lines printed after the message (empty: none)."""
        return ""

    def report(self) -> str:
        """The message the command line prints: headline, message, details."""
        text = f"{self.headline}: {self}"
        return f"{text}{self.details}" if self.details else text

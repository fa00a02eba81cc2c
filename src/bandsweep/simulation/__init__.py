"""One run: the driver :func:`~bandsweep.simulation.run.simulate`, its geometry, observers and
:class:`~bandsweep.simulation.result.Result`."""

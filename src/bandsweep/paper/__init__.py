"""The paper layer: sweep tables in, the paper's claims judged and its figures redrawn.

:mod:`~bandsweep.paper.tables` loads the tables and selects runs, :mod:`~bandsweep.paper.measures`
measures them, :mod:`~bandsweep.paper.claims` judges the claims, :mod:`~bandsweep.paper.report`
writes the markdown of ``bandsweep claims`` and :mod:`~bandsweep.paper.figures` draws the
figures of ``bandsweep figures``. Only the tables are read: nothing is simulated here.
"""

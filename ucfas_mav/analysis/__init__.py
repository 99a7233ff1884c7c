"""Analysis: run analysis of recorded logs, the report and the plots.

Import rule: ``analysis`` imports ``core``, ``reference``, ``mavlink`` (mode tables)
and ``log``; never ``flight`` or the commands.
"""

"""Log: the MCAP log format, its recorder, reader, tools and replay.

Import rule: ``log`` imports :mod:`ucfas_mav.core` and :mod:`ucfas_mav.mavlink`'s
codec and mode tables only.
"""

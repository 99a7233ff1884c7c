"""Log: the MCAP log format, its recorder, reader, tools and replay.

Import rule: ``log`` imports :mod:`ucfas_mav.core` and :mod:`ucfas_mav.mavlink`'s
codec and mode tables only. Of ``mcap`` it uses the public reader, writer, records and
summary; its internals only in :mod:`ucfas_mav.log._mcap_sink`. MCAP's record stream is
walked by :mod:`ucfas_mav.log.scan` alone (opcodes, framing, chunks, damaged files).
"""

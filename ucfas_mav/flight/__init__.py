"""Flight: the bridge loop that turns vehicle states into setpoints, and its session.

Import rule: ``flight`` imports the layers below it (``core``, ``control``,
``reference``, ``mavlink``, ``log``), never ``analysis`` or the commands.
"""

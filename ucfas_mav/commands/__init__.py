"""Sub-commands of the ``ucfas-mav`` CLI, one module each (see :mod:`ucfas_mav.cli`)."""

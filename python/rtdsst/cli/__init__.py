"""Command line of rtdsst: ``rtdsst`` (sub-commands) and ``rtdsst-up``."""

"""Serial out for servo rigs: the packet (``packet``), the line and its ports (``port``), the sink (``sink``) and the
reader behind ``python -m stream serial-dump`` (``dump``)."""

"""Live Link Face over UDP: the app's packet and its ``.gesichter`` capture (``packet``), and the live input and
output of weights (``link``)."""

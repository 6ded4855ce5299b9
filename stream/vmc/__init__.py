"""VMC (protocol v2.x) blendshape frames over OSC: its messages (``messages``), frames put together from them
(``frames``), and the live input and output (``link``)."""

"""OSC, the project's own layout and the floats layout game engines read: the wire format (``wire``, ``floats``),
incoming datagrams checked before they are parsed (``datagram``), the ``/face/frame`` input (``source``), the output
(``sink``) and a take sent as a capture rig would (``send``)."""

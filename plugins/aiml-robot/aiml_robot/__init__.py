"""aiml plugin for the pneumatic arm robot (``shared/robot-protocol.md``).

Foundation layers, each usable on its own:

* :mod:`aiml_robot.codec`: protocol-1 frames (CRC-16/CCITT-FALSE), typed requests and
  replies, a streaming :class:`~aiml_robot.codec.FrameReader`;
* :mod:`aiml_robot.firmware`: the firmware's safety state machine as a pure, clock-driven
  class over a pluggable plant physics;
* :mod:`aiml_robot.emulator`: that firmware served over a real pty (and TCP), with a time
  scale and fault injection, so the host path runs in tests without hardware.
"""

"""Stage 5: talking to a Dobot Magician over its serial protocol.

Three layers, each usable alone: ``protocol`` (bytes only), ``commands`` (typed requests and
replies) and ``client`` (stop-and-wait over any serial-like port). ``emulator`` speaks the same
protocol so everything above it runs without an arm. Nothing is imported here so that
``import calli.robot.protocol`` stays cheap.
"""

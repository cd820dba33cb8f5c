"""One module per ``horizon-nav`` subcommand: load inputs, call the library, shape the output.

cli.py only parses arguments and prints; these modules do the work a command needs around the
library (finding the built-in terrain, timing, writing plots).
"""

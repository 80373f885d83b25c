from grasptrace.cli import entry

entry()

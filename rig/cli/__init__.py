"""The lumirig command line: the composition root that wires configs, devices and stages."""

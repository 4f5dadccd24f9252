"""Error types that the CLI turns into one clear message and exit code 2."""


class LumirigError(Exception):
    """Base of every error caused by bad input or a device answering wrongly.

    The message must say which file, field or device is concerned, what was expected and what
    was found; the CLI prints it as it is, without a traceback.
    """


class ConfigError(LumirigError):
    """A config file that cannot be read, parsed or validated."""


class CaptureDirError(LumirigError):
    """A capture directory that is missing, inconsistent or incompatible."""


class JournalError(CaptureDirError):
    """A journal with a corrupt interior line or a duplicated shot."""


class DiskFullError(LumirigError):
    """A write that found no space left on the device (ENOSPC or a quota)."""

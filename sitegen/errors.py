"""Domain errors. Each carries one message that names what was wrong and where.

The CLI turns any of these into one message on stderr, without a traceback (a line per problem,
where a configuration or a catalog has several), and a non-zero exit status.
"""


class SitegenError(Exception):
    """Base of every error the tool reports to a user as a plain message."""


class ConfigError(SitegenError):
    """A configuration file has an unknown key, a bad value, or cannot be read."""


class CatalogError(SitegenError):
    """A crop catalog row is invalid (names the file, the row and the field)."""


class CropReadError(SitegenError):
    """A crop cannot be read (names the URL and what is missing or inconsistent)."""


class PhantomError(SitegenError):
    """A phantom recipe is unknown or has bad parameters."""


class StoreError(SitegenError):
    """The results store is missing, malformed or inconsistent."""


class StoreBusyError(StoreError):
    """Another sitegen build holds the results store (names its process). ``lock`` is the lock
    file it holds, ``reason`` the message without its advice (a waiting preview gives its own)."""

    def __init__(self, message: str, *, lock: str | None = None, reason: str | None = None):
        super().__init__(message)
        self.lock = lock
        self.reason = reason or message


class AnalysisError(SitegenError):
    """A crop cannot be analysed (names the crop and the reason)."""


class PageError(SitegenError, LookupError):
    """A content page or template asks a page helper for something that is not there (a table,
    a column, a figure): the author's mistake, reported with the page's file and line."""

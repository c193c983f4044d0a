"""The core every layer shares: the records and their validation, the error type, atomic files."""

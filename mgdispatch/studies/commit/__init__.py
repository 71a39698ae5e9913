"""Unit commitment over an operating day with frequency security (``mgdispatch commit``)."""

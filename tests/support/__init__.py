"""Code the tests share, and the tests of that code."""

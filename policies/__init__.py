"""The committed dance policies, one `NAME.pt` per built-in character (how each was made: README.md here).

A package so that a non-editable install ships them as package data beside the code.
"""

"""convoy.cli"""

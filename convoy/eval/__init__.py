"""convoy.eval"""

"""convoy.transport"""

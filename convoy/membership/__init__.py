"""convoy.membership"""

"""convoy.perception"""

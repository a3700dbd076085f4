"""convoy.sim"""

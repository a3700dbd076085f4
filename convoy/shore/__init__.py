"""convoy.shore"""

"""convoy.wire"""

"""convoy.control"""

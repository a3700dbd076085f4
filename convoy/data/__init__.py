"""convoy.data"""

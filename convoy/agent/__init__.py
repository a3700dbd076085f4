"""convoy.agent"""

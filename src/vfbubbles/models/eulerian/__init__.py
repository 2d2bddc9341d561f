"""models/eulerian"""

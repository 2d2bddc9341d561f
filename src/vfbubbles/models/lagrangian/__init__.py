"""models/lagrangian"""

"""Importing LeTac-MPC's public dataset: its files read safely, written as a gripkit dataset."""

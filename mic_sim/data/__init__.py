"""mic_sim.data"""

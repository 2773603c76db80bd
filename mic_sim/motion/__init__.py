"""mic_sim.motion"""

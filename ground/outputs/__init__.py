"""What the ground makes of a run: its summary and figures, the HTML report, the exports
for other tools and the live view."""

# No extra controller node parameters (the local planner's defaults).
{}

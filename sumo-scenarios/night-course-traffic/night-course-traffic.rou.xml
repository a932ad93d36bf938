<?xml version="1.0" encoding="UTF-8"?>
<!-- SUMO-driven traffic on the night course (Krauss car following, LC2013 lane changes).
     Egos are added over TraCI with the night course's vType `ego` and route `ego`. -->
<routes>
    <!-- The night course's ego vType and route (without the tires: this scenario is about
         traffic). -->
    <vType id="ego" length="4.50" width="1.80" minGap="2.50" speedFactor="1" speedDev="0" guiShape="passenger" color="0,0.6,1"/>
    <route id="ego" edges="e00 e01 e02 e03 e04 e05 e06 e07 e08 e09 e10 e11 e12 e13 e14 e15 e16 e17 e18 e19 e20 e21 e22 e23 e24 e25 e26 e27 e28 e29 e30 e31 e32 e33 e34 e35 e36"/>
    <!-- A slow car at 10 m/s in the right lane (sigma 0: no dawdling). -->
    <vType id="slow" length="4.50" width="1.80" minGap="2.50" maxSpeed="10" speedFactor="1" speedDev="0" sigma="0" color="1,1,0"/>
    <!-- Ordinary cars (SUMO's default speed spread) and trucks. -->
    <vType id="car" length="4.50" width="1.80" minGap="2.50" maxSpeed="25" speedFactor="1" speedDev="0.1" color="0.7,0.7,0.7"/>
    <vType id="truck" vClass="truck" length="12.00" width="2.50" minGap="3.00" maxSpeed="22" speedFactor="1" speedDev="0.05" color="0.5,0.3,0.1"/>
    <vehicle id="leader" type="slow" route="ego" depart="0.00" departLane="0" departPos="5" departSpeed="10"/>
    <flow id="left" type="car" route="ego" begin="0" end="600" vehsPerHour="600" departLane="1" departSpeed="max"/>
    <flow id="right" type="truck" route="ego" begin="30" end="600" vehsPerHour="120" departLane="0" departSpeed="max"/>
</routes>

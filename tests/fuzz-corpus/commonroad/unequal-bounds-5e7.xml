<?xml version="1.0"?>
<commonRoad timeStepSize="0.1" commonRoadVersion="2020a" benchmarkID="T-1">
  <lanelet id="1">
    <leftBound><point><x>-5e7</x><y>2</y></point><point><x>5e7</x><y>2</y></point></leftBound>
    <rightBound><point><x>0</x><y>-2</y></point><point><x>5</x><y>-2</y></point><point><x>5e7</x><y>-2</y></point></rightBound>
    <successor ref="2"/>
    <trafficSignRef ref="9"/>
  </lanelet>
  <lanelet id="2">
    <leftBound><point><x>10</x><y>2</y></point><point><x>20</x><y>2</y></point></leftBound>
    <rightBound><point><x>10</x><y>-2</y></point><point><x>20</x><y>-2</y></point></rightBound>
    <predecessor ref="1"/>
  </lanelet>
  <trafficSign id="9"><trafficSignElement><trafficSignID>R2-1</trafficSignID><additionalValue>13.4</additionalValue></trafficSignElement></trafficSign>
  <dynamicObstacle id="7">
    <type>car</type>
    <shape><rectangle><length>4.5</length><width>1.8</width></rectangle></shape>
    <initialState><position><point><x>1</x><y>0</y></point></position><orientation><exact>0.0</exact></orientation><time><exact>0</exact></time><velocity><exact>10</exact></velocity></initialState>
    <trajectory>
      <state><position><point><x>2</x><y>0</y></point></position><orientation><exact>0.01</exact></orientation><time><exact>1</exact></time><velocity><exact>10.5</exact></velocity></state>
    </trajectory>
  </dynamicObstacle>
  <staticObstacle id="8">
    <type>parkedVehicle</type>
    <shape><circle><radius>1</radius></circle></shape>
    <initialState><position><point><x>15</x><y>1</y></point></position><orientation><exact>0</exact></orientation><time><exact>0</exact></time></initialState>
  </staticObstacle>
  <planningProblem id="100"><goalState><position><lanelet ref="2"/></position></goalState></planningProblem>
</commonRoad>

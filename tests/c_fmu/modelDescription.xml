<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="Tank"
  guid="{5b0c7a52-9d2e-4c61-8f3a-7e1d2c4b9a10}"
  description="A tank that fills while its valve is open; the model ends when it is full"
  generationTool="hand-written C" variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="Tank" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true"
    canNotUseMemoryManagementFunctions="true"/>
  <UnitDefinitions>
    <Unit name="m3"><BaseUnit m="3"/></Unit>
    <Unit name="m3/s"><BaseUnit m="3" s="-1"/></Unit>
  </UnitDefinitions>
  <TypeDefinitions>
    <SimpleType name="Valve">
      <Enumeration>
        <Item name="closed" value="1"/>
        <Item name="open" value="2"/>
      </Enumeration>
    </SimpleType>
  </TypeDefinitions>
  <DefaultExperiment startTime="0" stopTime="5" stepSize="0.1"/>
  <ModelVariables>
    <ScalarVariable name="inflow" valueReference="0" causality="input" variability="continuous">
      <Real unit="m3/s" start="0"/></ScalarVariable>
    <ScalarVariable name="volume" valueReference="1" causality="output" variability="continuous">
      <Real unit="m3"/></ScalarVariable>
    <ScalarVariable name="capacity" valueReference="2" causality="parameter" variability="fixed">
      <Real unit="m3" start="1"/></ScalarVariable>
    <ScalarVariable name="v0" valueReference="3" causality="parameter" variability="fixed">
      <Real unit="m3" start="0"/></ScalarVariable>
    <ScalarVariable name="steps" valueReference="0" causality="output" variability="discrete">
      <Integer/></ScalarVariable>
    <ScalarVariable name="valve" valueReference="1" causality="input" variability="discrete">
      <Enumeration declaredType="Valve" start="2"/></ScalarVariable>
    <ScalarVariable name="valve_state" valueReference="2" causality="output" variability="discrete">
      <Enumeration declaredType="Valve"/></ScalarVariable>
    <ScalarVariable name="full" valueReference="0" causality="output" variability="discrete">
      <Boolean/></ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="2"/>
      <Unknown index="5"/>
      <Unknown index="7"/>
      <Unknown index="8"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
